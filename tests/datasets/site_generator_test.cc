#include "datasets/site_generator.h"

#include <map>
#include <set>

#include <gtest/gtest.h>

#include "core/error.h"
#include "datasets/mesh_sampling.h"

namespace mavis {
namespace {

// Geometry tests do not look at pixels: the smallest textures keep them fast.
SiteOptions Options(const std::string& preset, int seed) {
  SiteOptions o;
  o.preset = preset;
  o.seed = seed;
  o.texture_size = 64;
  return o;
}

std::map<Label, int> CountByClass(const Site& site) {
  std::map<Label, int> n;
  for (const SiteInstance& i : site.instances) ++n[i.label];
  return n;
}

// Every face: valid indices, non-zero area, label equal to its instance's class.
void ExpectConsistent(const Site& site) {
  const SiteMesh& m = site.mesh;
  ASSERT_EQ(m.uv.size(), m.vertices.size());
  ASSERT_EQ(m.face_label.size(), m.faces.size());
  ASSERT_EQ(m.face_instance.size(), m.faces.size());
  ASSERT_EQ(m.face_material.size(), m.faces.size());
  std::map<int, Label> label_of;
  for (const SiteInstance& i : site.instances) {
    EXPECT_TRUE(label_of.emplace(i.id, i.label).second) << "duplicate instance id " << i.id;
    EXPECT_TRUE((i.bbox_min.array() <= i.bbox_max.array()).all()) << i.id;
  }
  std::set<int> seen;
  for (std::size_t f = 0; f < m.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) ASSERT_LT(static_cast<std::size_t>(m.faces[f][k]), m.vertices.size());
    const Eigen::Vector3f a = m.vertices[m.faces[f][0]], b = m.vertices[m.faces[f][1]], c = m.vertices[m.faces[f][2]];
    EXPECT_GT((b - a).cross(c - a).norm(), 1e-6f) << "zero-area face " << f;
    ASSERT_LT(m.face_material[f], site.materials.size());
    const int id = m.face_instance[f];
    if (id < 0) {
      EXPECT_EQ(m.face_label[f], static_cast<int>(Label::kOther)) << "face " << f << " has a label but no instance";
      continue;
    }
    ASSERT_TRUE(label_of.count(id)) << "face " << f << " instance " << id;
    EXPECT_EQ(m.face_label[f], static_cast<int>(label_of[id])) << "face " << f;
    seen.insert(id);
  }
  EXPECT_EQ(seen.size(), label_of.size()) << "an instance has no faces";
}

// A closed surface with outward faces encloses positive volume (divergence theorem), and
// each instance's part should too: sum of signed tetrahedra from the origin.
double SignedVolume(const Site& site, int instance) {
  double v = 0;
  const SiteMesh& m = site.mesh;
  for (std::size_t f = 0; f < m.faces.size(); ++f) {
    if (m.face_instance[f] != instance) continue;
    const Eigen::Vector3d a = m.vertices[m.faces[f][0]].cast<double>(), b = m.vertices[m.faces[f][1]].cast<double>(),
                          c = m.vertices[m.faces[f][2]].cast<double>();
    v += a.dot(b.cross(c)) / 6;
  }
  return v;
}

TEST(SiteGenerator, PaperHallIs80x50x7WithExactly27Columns) {
  for (int seed = 1; seed <= 5; ++seed) {
    SCOPED_TRACE(seed);
    const Site site = GenerateSite(Options("paper", seed));
    EXPECT_EQ(site.bounds_min, Eigen::Vector3d(0, 0, 0));
    EXPECT_EQ(site.bounds_max, Eigen::Vector3d(80, 50, 7));
    const auto n = CountByClass(site);
    EXPECT_EQ(n.at(Label::kColumn), 27);
    EXPECT_GE(n.at(Label::kWall), 12);
    EXPECT_EQ(n.at(Label::kGround), 1);
    EXPECT_EQ(n.at(Label::kRoof), 1);
    int round = 0;
    for (const SiteInstance& i : site.instances) {
      if (i.label != Label::kColumn) continue;
      round += i.round;
      EXPECT_GE(std::min(i.size.x(), i.size.y()), 0.4 - 1e-9);
      EXPECT_LE(std::max(i.size.x(), i.size.y()), 0.8 + 1e-9);
      EXPECT_NEAR(i.bbox_min.z(), 0, 1e-5);
      EXPECT_NEAR(i.bbox_max.z(), 7, 1e-5);
      EXPECT_GT(SignedVolume(site, i.id), 0) << "column " << i.id << " faces inwards";
    }
    for (const SiteInstance& i : site.instances) {
      // Walls, slabs, dock and ramp are closed and outward too: volume ~ their boxes.
      const double v = SignedVolume(site, i.id);
      EXPECT_GT(v, 0) << "instance " << i.id << " faces inwards";
      if (i.label == Label::kWall) {
        EXPECT_LE(v, i.size.prod() * 1.0001) << i.id;
      }
    }
    EXPECT_GT(round, 3);
    EXPECT_LT(round, 24);
    ExpectConsistent(site);
    EXPECT_LT(site.mesh.faces.size(), 60000u);
  }
}

TEST(SiteGenerator, PaperInnerWallFacesLieOnTheBounds) {
  const Site site = GenerateSite(Options("paper", 3));
  // The outer walls' faces towards the hall sit exactly on x = 0, x = 80, y = 0, y = 50.
  std::set<int> planes;
  const SiteMesh& m = site.mesh;
  for (std::size_t f = 0; f < m.faces.size(); ++f) {
    if (m.face_label[f] != static_cast<int>(Label::kWall)) continue;
    const Eigen::Vector3f a = m.vertices[m.faces[f][0]], b = m.vertices[m.faces[f][1]], c = m.vertices[m.faces[f][2]];
    const Eigen::Vector3f n = (b - a).cross(c - a).normalized();
    if (a.x() == 0 && b.x() == 0 && n.x() > 0.99f) planes.insert(0);
    if (a.x() == 80 && b.x() == 80 && n.x() < -0.99f) planes.insert(1);
    if (a.y() == 0 && b.y() == 0 && n.y() > 0.99f) planes.insert(2);
    if (a.y() == 50 && b.y() == 50 && n.y() < -0.99f) planes.insert(3);
  }
  EXPECT_EQ(planes.size(), 4u);
}

TEST(SiteGenerator, PaperHasAPilasterTouchingAWall) {
  const Site site = GenerateSite(Options("paper", 2));
  bool found = false;
  for (const SiteInstance& c : site.instances) {
    if (c.label != Label::kColumn) continue;
    found = found || std::abs(c.bbox_max.x() - 80) < 1e-4 || std::abs(c.bbox_min.x()) < 1e-4 ||
            std::abs(c.bbox_max.y() - 50) < 1e-4 || std::abs(c.bbox_min.y()) < 1e-4;
  }
  EXPECT_TRUE(found);
}

TEST(SiteGenerator, WallsHaveSeveralOrientations) {
  const Site site = GenerateSite(Options("paper", 1));
  std::set<long> normals;
  for (const SiteInstance& w : site.instances) {
    if (w.label == Label::kWall) normals.insert(std::lround(std::atan2(w.normal.y(), w.normal.x()) * 180 / M_PI));
  }
  EXPECT_GE(normals.size(), 5u);  // four axis directions plus the angled wall
}

TEST(SiteGenerator, SameSeedSameSiteOtherSeedSameCharacter) {
  const Site a = GenerateSite(Options("paper", 7)), b = GenerateSite(Options("paper", 7));
  ASSERT_EQ(a.mesh.vertices.size(), b.mesh.vertices.size());
  ASSERT_EQ(a.mesh.faces.size(), b.mesh.faces.size());
  EXPECT_EQ(a.mesh.vertices, b.mesh.vertices);
  EXPECT_EQ(a.mesh.uv, b.mesh.uv);
  EXPECT_EQ(a.mesh.faces, b.mesh.faces);
  EXPECT_EQ(a.mesh.face_instance, b.mesh.face_instance);
  for (std::size_t i = 0; i < a.materials.size(); ++i) {
    EXPECT_EQ(cv::norm(a.materials[i].texture, b.materials[i].texture, cv::NORM_INF), 0) << a.materials[i].name;
  }
  const Site c = GenerateSite(Options("paper", 8));
  EXPECT_EQ(CountByClass(a), CountByClass(c));
  double moved = 0;
  for (std::size_t i = 0; i < a.instances.size(); ++i) {
    ASSERT_EQ(a.instances[i].id, c.instances[i].id);
    moved += (a.instances[i].centre - c.instances[i].centre).norm();
  }
  EXPECT_GT(moved, 1.0);
}

// Clutter standing on the floor keeps clear of every column, so an orbit at inspection
// distance (about 2 m from the surface) never flies through a box or a machine.
TEST(SiteGenerator, FloorClutterKeepsClearOfColumns) {
  for (const std::string preset : {"paper", "small"}) {
    for (int seed = 1; seed <= 3; ++seed) {
      const Site site = GenerateSite(Options(preset, seed));
      double nearest = 1e9;
      const SiteMesh& m = site.mesh;
      for (std::size_t f = 0; f < m.faces.size(); ++f) {
        if (m.face_label[f] != static_cast<int>(Label::kOther)) continue;
        for (int k = 0; k < 3; ++k) {
          const Eigen::Vector3d v = m.vertices[m.faces[f][k]].cast<double>();
          if (v.z() > 3.0 || v.x() < 0 || v.y() < 0) continue;  // overhead services, the door shutter
          for (const SiteInstance& c : site.instances) {
            if (c.label != Label::kColumn) continue;
            const Eigen::Vector2d lo = c.bbox_min.head<2>(), hi = c.bbox_max.head<2>();
            const Eigen::Vector2d d = (lo - v.head<2>()).cwiseMax(v.head<2>() - hi).cwiseMax(0.0);
            nearest = std::min(nearest, d.norm());
          }
        }
      }
      EXPECT_GE(nearest, 2.4) << preset << " seed " << seed;
    }
  }
}

TEST(SiteGenerator, SmallAndTunnelPresets) {
  const Site small = GenerateSite(Options("small", 1));
  EXPECT_EQ(small.bounds_max, Eigen::Vector3d(16, 12, 4));
  EXPECT_EQ(CountByClass(small).at(Label::kColumn), 4);
  EXPECT_EQ(CountByClass(small).at(Label::kWall), 6);  // 4 outer + 2 interior
  ExpectConsistent(small);
  const Site tunnel = GenerateSite(Options("tunnel", 1));
  EXPECT_EQ(tunnel.bounds_max, Eigen::Vector3d(100, 6, 3.5));
  EXPECT_EQ(CountByClass(tunnel).at(Label::kColumn), 4);
  ExpectConsistent(tunnel);
}

TEST(SiteGenerator, TexturePoorWallsAreWhite) {
  SiteOptions o = Options("small", 1);
  o.texture_poor_walls = true;
  const Site site = GenerateSite(o);
  for (std::size_t f = 0; f < site.mesh.faces.size(); ++f) {
    if (site.mesh.face_label[f] == static_cast<int>(Label::kWall)) {
      EXPECT_EQ(site.materials[site.mesh.face_material[f]].name, "white_wall");
    }
  }
}

TEST(SiteGenerator, BadOptionsNameTheField) {
  SiteOptions o;
  o.preset = "castle";
  EXPECT_THROW(GenerateSite(o), InputError);
  o = SiteOptions();
  o.texture_size = 100;
  try {
    o.Check();
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("texture_size"), std::string::npos);
  }
}

// The `random` preset: another hall on every seed, each holding every case perception must
// handle (docs/sites.md), described in site.features.
std::map<std::string, std::vector<nlohmann::json>> FeaturesByKind(const Site& site) {
  std::map<std::string, std::vector<nlohmann::json>> f;
  for (const nlohmann::json& j : site.features) f[j["kind"].get<std::string>()].push_back(j);
  return f;
}

Eigen::Vector3d Corner(const nlohmann::json& f, const char* key) {
  return Eigen::Vector3d(f[key][0].get<double>(), f[key][1].get<double>(), f[key][2].get<double>());
}
Eigen::Vector3d BoxMin(const nlohmann::json& f) { return Corner(f, "bbox_min"); }
Eigen::Vector3d BoxMax(const nlohmann::json& f) { return Corner(f, "bbox_max"); }

LabelledCloud Samples(const Site& site, double density = 200) {
  MeshSamplingOptions o;
  o.density = density;
  return SampleSite(site, o);
}

TEST(SiteGeneratorRandom, EverySeedIsAnotherHallWithEveryCase) {
  constexpr int kSeeds = 12;
  std::set<std::vector<double>> sizes;
  std::map<std::string, int> seeds_with;
  for (int seed = 1; seed <= kSeeds; ++seed) {
    const Site site = GenerateSite(Options("random", seed));
    ExpectConsistent(site);
    sizes.insert(std::vector<double>{site.bounds_max.x(), site.bounds_max.y(), site.bounds_max.z()});
    const auto f = FeaturesByKind(site);
    for (const auto& [kind, list] : f) seeds_with[kind] += !list.empty();
    EXPECT_EQ(f.count("ramp") + f.count("steps"), 1u) << seed;
    for (const SiteInstance& i : site.instances) {
      if (i.label == Label::kColumn) EXPECT_GT(SignedVolume(site, i.id), 0) << "seed " << seed << " column " << i.id;
    }
    EXPECT_GE(CountByClass(site).at(Label::kColumn), 6) << seed;
    EXPECT_GE(CountByClass(site).at(Label::kWall), 8) << seed;
  }
  EXPECT_EQ(sizes.size(), static_cast<std::size_t>(kSeeds));
  for (const char* kind : {"platform", "partition", "door", "pilaster", "round_column", "rectangular_column",
                           "h_column", "board", "cabinet"}) {
    EXPECT_EQ(seeds_with[kind], kSeeds) << kind;
  }
  // Placed by rejection sampling, so a seed may miss one; most seeds have each.
  for (const char* kind : {"window", "l_wall", "t_wall", "recess_wall", "soffit", "column_in_clutter"}) {
    EXPECT_GE(seeds_with[kind], kSeeds / 2) << kind;
  }
  EXPECT_GE(seeds_with["ramp"], 2);
  EXPECT_GE(seeds_with["steps"], 2);
  const Site a = GenerateSite(Options("random", 5)), b = GenerateSite(Options("random", 5));
  EXPECT_EQ(a.mesh.vertices, b.mesh.vertices);
  EXPECT_EQ(a.mesh.faces, b.mesh.faces);
  EXPECT_EQ(a.features, b.features);
}

// Free-standing columns keep an orbit's clearance from walls and from each other.
TEST(SiteGeneratorRandom, ColumnsStandClearOfWallsAndEachOther) {
  for (int seed = 1; seed <= 4; ++seed) {
    const Site site = GenerateSite(Options("random", seed));
    std::set<int> pilasters;
    const auto features = FeaturesByKind(site);
    for (const auto& p : features.at("pilaster")) pilasters.insert(p["instance"].get<int>());
    const LabelledCloud cloud = Samples(site, 50);
    std::vector<const SiteInstance*> columns;
    for (const SiteInstance& i : site.instances) {
      if (i.label == Label::kColumn && !pilasters.count(i.id)) columns.push_back(&i);
    }
    for (const SiteInstance* c : columns) {
      const double radius = Eigen::Vector2d(c->size.x(), c->size.y()).norm() / 2;
      double nearest = 1e9;
      for (std::size_t k = 0; k < cloud.size(); ++k) {
        if (cloud.label[k] == static_cast<int>(Label::kWall)) {
          nearest = std::min(nearest, (cloud.points[k].head<2>().cast<double>() - c->centre.head<2>()).norm());
        }
      }
      EXPECT_GT(nearest - radius, 1.0) << "seed " << seed << " column " << c->id;
      for (const SiteInstance* d : columns) {
        if (d != c) EXPECT_GT((c->centre - d->centre).norm(), 2.9) << "seed " << seed << " columns " << c->id << " " << d->id;
      }
    }
  }
}

// A window is a hole through its wall, and the wall around it stays one instance.
TEST(SiteGeneratorRandom, OpeningsAreOpenAndTheirWallIsOneInstance) {
  int windows = 0;
  for (int seed = 1; seed <= 4; ++seed) {
    const Site site = GenerateSite(Options("random", seed));
    const LabelledCloud cloud = Samples(site);
    const auto features = FeaturesByKind(site);
    if (!features.count("window")) continue;
    for (const auto& w : features.at("window")) {
      ++windows;
      const Eigen::Vector3d lo = BoxMin(w), hi = BoxMax(w);
      const bool along_x = hi.x() - lo.x() > hi.y() - lo.y();
      const Eigen::Vector3d shrink(along_x ? 0.02 : -0.01, along_x ? -0.01 : 0.02, 0.02);
      int inside = 0;
      std::set<int> around;  // wall instances just left, right, below and above
      std::map<int, int> sides;
      for (std::size_t k = 0; k < cloud.size(); ++k) {
        const Eigen::Vector3d p = cloud.points[k].cast<double>();
        if ((p.array() > (lo + shrink).array()).all() && (p.array() < (hi - shrink).array()).all()) ++inside;
        const Eigen::Vector3d grow = Eigen::Vector3d(along_x ? 0.4 : 0.02, along_x ? 0.02 : 0.4, 0.3);
        if ((p.array() > (lo - grow).array()).all() && (p.array() < (hi + grow).array()).all() &&
            cloud.label[k] == static_cast<int>(Label::kWall)) {
          around.insert(cloud.instance[k]);
          const double u = along_x ? p.x() : p.y(), ulo = along_x ? lo.x() : lo.y(), uhi = along_x ? hi.x() : hi.y();
          sides[u < ulo ? 0 : u > uhi ? 1 : p.z() < lo.z() ? 2 : 3] += 1;
        }
      }
      EXPECT_EQ(inside, 0) << "seed " << seed << ": points inside a window";
      EXPECT_EQ(around.size(), 1u) << "seed " << seed;
      EXPECT_EQ(sides.size(), 4u) << "seed " << seed << ": wall on every side of the window";
    }
  }
  EXPECT_GE(windows, 3);
}

// Platforms, ramps and steps are ground at their own heights, soffits roof below the roof,
// pilasters stand against an outer wall, and the clutter by a column touches it.
TEST(SiteGeneratorRandom, CasesCarryTheirLabels) {
  for (int seed = 1; seed <= 4; ++seed) {
    const Site site = GenerateSite(Options("random", seed));
    const LabelledCloud cloud = Samples(site);
    auto labels_on = [&](const nlohmann::json& f, double z) {
      std::map<int, int> n;
      const Eigen::Vector3d lo = BoxMin(f), hi = BoxMax(f);
      for (std::size_t k = 0; k < cloud.size(); ++k) {
        const Eigen::Vector3d p = cloud.points[k].cast<double>();
        if (p.x() > lo.x() + 0.05 && p.x() < hi.x() - 0.05 && p.y() > lo.y() + 0.05 && p.y() < hi.y() - 0.05 &&
            std::abs(p.z() - z) < 1e-3) {
          ++n[cloud.label[k]];
        }
      }
      return n;
    };
    const auto f = FeaturesByKind(site);
    for (const auto& p : f.at("platform")) {
      const auto n = labels_on(p, BoxMax(p).z());
      EXPECT_GT(n.count(1) ? n.at(1) : 0, 100) << seed;
      EXPECT_EQ(n.size(), 1u) << seed << ": only ground on the platform";
    }
    for (const char* kind : {"soffit", "beam"}) {
      if (!f.count(kind)) continue;
      for (const auto& s : f.at(kind)) {
        const auto n = labels_on(s, BoxMin(s).z());
        EXPECT_GT(n.count(2) ? n.at(2) : 0, 10) << seed << " " << kind;
      }
    }
    for (const auto& p : f.at("pilaster")) {
      const Eigen::Vector3d lo = BoxMin(p), hi = BoxMax(p);
      const double gap = std::min({lo.x() - site.bounds_min.x(), lo.y() - site.bounds_min.y(),
                                   site.bounds_max.x() - hi.x(), site.bounds_max.y() - hi.y()});
      EXPECT_NEAR(gap, 0.0, 1e-5) << seed;
    }
    if (f.count("clutter_at_column")) {
      const auto& clutter = f.at("clutter_at_column")[0];
      const int id = f.at("column_in_clutter")[0]["instance"];
      for (const SiteInstance& c : site.instances) {
        if (c.id != id) continue;
        const Eigen::Vector2d gap = (BoxMin(clutter).head<2>() - c.bbox_max.head<2>())
                                        .cwiseMax(c.bbox_min.head<2>() - BoxMax(clutter).head<2>())
                                        .cwiseMax(0.0);
        EXPECT_LT(gap.norm(), 0.05) << seed;
      }
    }
  }
}

}  // namespace
}  // namespace mavis
