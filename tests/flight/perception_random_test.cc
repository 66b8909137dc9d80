// Segmentation on the `random` preset, one case of the generator at a time: openings,
// partitions, L/T/recessed walls, pilasters, H-section columns, platforms and soffits
// (docs/sites.md, site.json "features"). Mesh samples, so every face is seen; the survey-map
// figures over 20 seeds are benchmarks/flight/perception_random.py's.
#include <map>
#include <random>
#include <set>
#include <string>

#include <gtest/gtest.h>

#include "datasets/mesh_sampling.h"
#include "datasets/site_generator.h"
#include "flight/perception/segment.h"

namespace mavis {
namespace {

struct Case {
  Site site;
  LabelledCloud cloud;
  Segmentation seg;
  nlohmann::json metrics;
};

Case SegmentSite(int seed) {
  SiteOptions site_options;
  site_options.preset = "random";
  site_options.seed = seed;
  site_options.texture_size = 64;
  Case c{GenerateSite(site_options), {}, {}, {}};
  MeshSamplingOptions sampling;
  sampling.density = 150;
  sampling.seed = seed;
  c.cloud = SampleSite(c.site, sampling);
  std::mt19937 rng(seed);
  std::normal_distribution<float> noise(0.0f, 0.015f);
  for (auto& p : c.cloud.points) p += Eigen::Vector3f(noise(rng), noise(rng), noise(rng));
  c.seg = Segment(SegmentOptions{}, c.cloud.points);
  c.metrics = SegmentMetrics(c.seg.label, c.seg.instance, c.cloud.label, c.cloud.instance);
  return c;
}

Eigen::Vector3d Corner(const nlohmann::json& f, const char* key) {
  return Eigen::Vector3d(f[key][0].get<double>(), f[key][1].get<double>(), f[key][2].get<double>());
}

// Share of the truth points on a feature's horizontal face at `z` that segmentation labels `label`.
double ShareOnFace(const Case& c, const nlohmann::json& f, double z, Label label) {
  const Eigen::Vector3d lo = Corner(f, "bbox_min"), hi = Corner(f, "bbox_max");
  double n = 0, hit = 0;
  for (std::size_t i = 0; i < c.cloud.size(); ++i) {
    const Eigen::Vector3f& p = c.cloud.points[i];
    if (p.x() > lo.x() + 0.15 && p.x() < hi.x() - 0.15 && p.y() > lo.y() + 0.15 && p.y() < hi.y() - 0.15 &&
        std::abs(p.z() - z) < 0.05) {
      ++n;
      hit += c.seg.label[i] == static_cast<std::uint8_t>(label);
    }
  }
  return n > 0 ? hit / n : 0.0;
}

class SegmentRandomSite : public testing::TestWithParam<int> {};

TEST_P(SegmentRandomSite, EveryCaseIsFoundWithItsLabel) {
  const Case c = SegmentSite(GetParam());
  const nlohmann::json& m = c.metrics;
  std::set<int> missed;
  for (const char* cls : {"column", "wall"}) {
    for (int id : m[cls]["missed_truth_ids"]) missed.insert(id);
  }
  EXPECT_GE(m["ground"]["f1"].get<double>(), 0.98) << m.dump();
  EXPECT_GE(m["roof"]["f1"].get<double>(), 0.98) << m.dump();
  std::map<std::string, int> found, of;
  for (const nlohmann::json& f : c.site.features) {
    const std::string kind = f["kind"];
    const int id = f["instance"];
    if (id >= 0) {
      ++of[kind];
      found[kind] += !missed.count(id);
      EXPECT_FALSE(missed.count(id)) << kind << " " << id << " missed: " << m.dump();
    }
    if (kind == "platform") EXPECT_GE(ShareOnFace(c, f, Corner(f, "bbox_max").z(), Label::kGround), 0.95) << kind;
    if (kind == "soffit") EXPECT_GE(ShareOnFace(c, f, Corner(f, "bbox_min").z(), Label::kRoof), 0.9) << kind;
    if (kind == "window" || kind == "door") {
      // The outer wall around an opening is one instance, and it is found.
      const Eigen::Vector3d centre = 0.5 * (Corner(f, "bbox_min") + Corner(f, "bbox_max"));
      for (const SiteInstance& w : c.site.instances) {
        if (w.label != Label::kWall || (centre.head<2>().array() < w.bbox_min.head<2>().array() - 0.01).any() ||
            (centre.head<2>().array() > w.bbox_max.head<2>().array() + 0.01).any()) {
          continue;
        }
        EXPECT_FALSE(missed.count(w.id)) << kind << " in wall " << w.id << ": " << m.dump();
      }
    }
  }
  for (const char* kind : {"partition", "pilaster", "h_column", "round_column", "rectangular_column"}) {
    EXPECT_GT(of[kind], 0) << kind;
  }
  EXPECT_LE(m["column"]["predicted"].get<int>(), m["column"]["truth"].get<int>() + 1) << m.dump();
  EXPECT_LE(m["wall"]["predicted"].get<int>(), m["wall"]["truth"].get<int>() + 1) << m.dump();
}

INSTANTIATE_TEST_SUITE_P(Seeds, SegmentRandomSite, testing::Values(1, 2));

}  // namespace
}  // namespace mavis
