#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <string>

#include <gtest/gtest.h>

#include "core/error.h"
#include "datasets/point_cloud.h"
#include "flight/perception/segment.h"
#include "tests/flight/perception_scene.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

// The hall: every column (free, pilaster, in clutter) and wall found, surfaces near-perfect.
TEST(Segment, HallMatchesTruth) {
  const LabelledCloud hall = test::MakeHall(1);
  const Segmentation s = Segment(SegmentOptions{}, hall.points);
  const nlohmann::json m = SegmentMetrics(s.label, s.instance, hall.label, hall.instance);
  EXPECT_GE(m["ground"]["f1"].get<double>(), 0.985) << m.dump();
  EXPECT_GE(m["roof"]["f1"].get<double>(), 0.985) << m.dump();
  EXPECT_EQ(m["column"]["f1"].get<double>(), 1.0) << m.dump();
  EXPECT_EQ(m["wall"]["f1"].get<double>(), 1.0) << m.dump();
  EXPECT_GE(m["wall_extraction_ratio"].get<double>(), 0.95) << m.dump();
  int columns = 0;
  for (const SiteInstance& in : s.instances) {
    if (in.label != Label::kColumn) continue;
    ++columns;
    EXPECT_NEAR(in.size.z(), 5.0, 0.2);
    if (std::abs(in.centre.x() - 5.0) < 0.3 && std::abs(in.centre.y() - 7.0) < 0.3) {
      EXPECT_TRUE(in.round);
      EXPECT_NEAR(in.size.x(), 0.6, 0.06);
    }
    if (std::abs(in.centre.x() - 10.0) < 0.3) {
      EXPECT_FALSE(in.round);
      EXPECT_NEAR(in.size.x(), 0.5, 0.06);
      EXPECT_NEAR(in.size.y(), 0.5, 0.06);
    }
  }
  EXPECT_EQ(columns, 4);
}

// A raised dock (its front and side faces are ground in the truth, like the site generator's)
// and a beam under the roof crossing two columns: risers are ground, the beam is roof and
// neither the beam nor the columns become walls.
TEST(Segment, DockRisersAndBeamOverColumns) {
  test::SceneBuilder b(4);
  b.cloud = test::MakeHall(4);
  b.Rect({18, 10, 1.2}, {6, 0, 0}, {0, 4, 0}, test::kGround, 0);
  b.Rect({18, 10, 0}, {6, 0, 0}, {0, 0, 1.2}, test::kGround, 0);
  b.Rect({18, 10, 0}, {0, 4, 0}, {0, 0, 1.2}, test::kGround, 0);
  const std::size_t beam_begin = b.cloud.size();
  b.Box({0.2, 6.8, 4.3}, {15.8, 7.2, 5.0}, test::kRoof, 1, false);
  const std::size_t beam_end = b.cloud.size();
  const LabelledCloud& cloud = b.cloud;
  const Segmentation s = Segment(SegmentOptions{}, cloud.points);
  const nlohmann::json m = SegmentMetrics(s.label, s.instance, cloud.label, cloud.instance);
  EXPECT_EQ(m["column"]["f1"].get<double>(), 1.0) << m.dump();
  EXPECT_EQ(m["wall"]["f1"].get<double>(), 1.0) << m.dump();
  EXPECT_GE(m["ground"]["f1"].get<double>(), 0.98) << m.dump();
  EXPECT_GE(m["roof"]["f1"].get<double>(), 0.98) << m.dump();
  int riser = 0, riser_ground = 0, beam_roof = 0;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const auto& p = cloud.points[i];
    if (cloud.label[i] == test::kGround && p.z() > 0.2 && p.z() < 1.0 && (std::abs(p.y() - 10) < 0.05 || std::abs(p.x() - 18) < 0.05)) {
      ++riser;
      riser_ground += s.label[i] == test::kGround;
    }
  }
  for (std::size_t i = beam_begin; i < beam_end; ++i) beam_roof += s.label[i] == test::kRoof;
  ASSERT_GT(riser, 100);
  EXPECT_GE(riser_ground, 0.9 * riser);
  EXPECT_GE(beam_roof, 0.9 * static_cast<double>(beam_end - beam_begin));
}

TEST(Segment, ColumnSectionRoundVersusRectangle) {
  std::vector<Eigen::Vector2d> circle, box;
  for (int k = 0; k < 400; ++k) {
    const double t = 2 * std::numbers::pi * k / 400;
    circle.emplace_back(3 + 0.4 * std::cos(t), -1 + 0.4 * std::sin(t));
    const double s = (k % 100) / 100.0 - 0.5;  // 4 sides of a 0.8 x 0.5 box rotated by 30 degrees
    const Eigen::Vector2d local = k < 100 ? Eigen::Vector2d(0.8 * s, -0.25) : k < 200 ? Eigen::Vector2d(0.8 * s, 0.25)
                                : k < 300 ? Eigen::Vector2d(-0.4, 0.5 * s) : Eigen::Vector2d(0.4, 0.5 * s);
    const double a = std::numbers::pi / 6;
    box.emplace_back(std::cos(a) * local.x() - std::sin(a) * local.y() + 1, std::sin(a) * local.x() + std::cos(a) * local.y());
  }
  const ColumnSection c = FitColumnSection(circle);
  EXPECT_TRUE(c.round);
  EXPECT_NEAR(c.width, 0.8, 1e-3);
  EXPECT_NEAR(c.centre.x(), 3.0, 1e-3);
  const ColumnSection r = FitColumnSection(box);
  EXPECT_FALSE(r.round);
  EXPECT_NEAR(std::max(r.width, r.depth), 0.8, 0.02);
  EXPECT_NEAR(std::min(r.width, r.depth), 0.5, 0.02);
  EXPECT_NEAR(r.centre.x(), 1.0, 0.01);
  EXPECT_THROW(FitColumnSection({{0, 0}}), InputError);
}

TEST(Segment, MetricsMatchOneToOne) {
  // Truth: two walls of 4 points; prediction merges them into one: IoU 0.5 with each, so one match.
  const std::vector<std::uint8_t> label(8, 3), truth_label(8, 3);
  const std::vector<std::int32_t> pred(8, 7), truth{1, 1, 1, 1, 2, 2, 2, 2};
  const nlohmann::json m = SegmentMetrics(label, pred, truth_label, truth, 0.5, 1);
  EXPECT_EQ(m["wall"]["matched"].get<int>(), 1);
  EXPECT_DOUBLE_EQ(m["wall"]["precision"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(m["wall"]["recall"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(m["wall_extraction_ratio"].get<double>(), 0.5);
  // A truth instance the map hardly shows is not scored, and is listed.
  const std::vector<std::int32_t> split{7, 7, 7, 7, 7, 7, 7, 8};
  const std::vector<std::int32_t> truth_with_speck{1, 1, 1, 1, 1, 1, 1, 2};
  const nlohmann::json u = SegmentMetrics(label, split, truth_label, truth_with_speck, 0.5, 2);
  EXPECT_EQ(u["wall"]["truth"].get<int>(), 1);
  EXPECT_DOUBLE_EQ(u["wall"]["recall"].get<double>(), 1.0);
  EXPECT_EQ(u["wall"]["unobserved_truth_ids"], nlohmann::json::array({2}));
}

// Robustness: each a clear error or a sensible empty result, never a crash.
TEST(SegmentRobustness, EmptyCloud) {
  const Segmentation s = Segment(SegmentOptions{}, {});
  EXPECT_TRUE(s.label.empty());
  EXPECT_TRUE(s.instances.empty());
}

TEST(SegmentRobustness, NoGround) {
  // A lone vertical wall, nothing under it.
  std::vector<Eigen::Vector3f> wall;
  for (float x = 0; x < 4; x += 0.05f) {
    for (float z = 2; z < 5; z += 0.05f) wall.emplace_back(x, 0.0f, z);
  }
  const Segmentation s = Segment(SegmentOptions{}, wall);
  ASSERT_EQ(s.label.size(), wall.size());
  EXPECT_FALSE(s.ground_found);
  for (std::uint8_t l : s.label) ASSERT_NE(l, static_cast<std::uint8_t>(Label::kGround));
}

TEST(SegmentRobustness, NanPoints) {
  LabelledCloud hall = test::MakeHall(2);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (std::size_t i = 0; i < hall.points.size(); i += 97) hall.points[i] = Eigen::Vector3f(nan, 0, nan);
  hall.points.push_back(Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity()));
  const Segmentation s = Segment(SegmentOptions{}, hall.points);
  ASSERT_EQ(s.label.size(), hall.points.size());
  EXPECT_EQ(s.label[0], 0);
  EXPECT_EQ(s.instance[0], -1);
  EXPECT_EQ(s.label.back(), 0);
  EXPECT_TRUE(s.ground_found);
  EXPECT_TRUE(s.roof_found);
  const std::vector<Eigen::Vector3f> only_nan(5, Eigen::Vector3f::Constant(nan));
  const Segmentation none = Segment(SegmentOptions{}, only_nan);
  EXPECT_EQ(none.label, std::vector<std::uint8_t>(5, 0));
}

// A fuzzed binary PLY whose one coordinate had a bit flipped to ~1.5e5 m made segment run for
// more than 5 minutes (the cloth spanned 150 km). The far point is left out, the rest segmented
// as before.
TEST(SegmentRobustness, OneCoordinateFlippedFarAwayIsLeftOut) {
  const LabelledCloud hall = test::MakeHall(3);
  const Segmentation clean = Segment(SegmentOptions{}, hall.points);
  LabelledCloud flipped = hall;
  const std::size_t k = hall.points.size() / 3;
  flipped.points[k].x() = 1.5e5f;
  const fs::path dir = fs::temp_directory_path() / "mavis_perception_far_point";
  fs::remove_all(dir);
  fs::create_directories(dir);
  WriteCloud(dir / "map.ply", flipped);
  const nlohmann::json result = RunSegment(SegmentOptions{}, dir / "map.ply", nullptr, dir / "out");
  EXPECT_EQ(result["far_points"], 1);
  const LabelledCloud out = ReadCloud(dir / "out" / "segments.ply");
  ASSERT_EQ(out.points.size(), hall.points.size());
  EXPECT_EQ(out.label[k], 0);
  EXPECT_EQ(out.instance[k], -1);
  const nlohmann::json before = SegmentMetrics(clean.label, clean.instance, hall.label, hall.instance);
  const nlohmann::json after = SegmentMetrics(out.label, out.instance, hall.label, hall.instance);
  EXPECT_NEAR(after["ground"]["f1"].get<double>(), before["ground"]["f1"].get<double>(), 1e-3);
  EXPECT_EQ(after["column"]["f1"], before["column"]["f1"]);
  EXPECT_EQ(after["wall"]["f1"], before["wall"]["f1"]);
  EXPECT_EQ(FarFromTheMap(hall.points), std::vector<std::uint8_t>(hall.points.size(), 0));  // nothing real is far
  fs::remove_all(dir);
}

TEST(SegmentRobustness, TruncatedPlyIsAnInputError) {
  const fs::path dir = fs::temp_directory_path() / "mavis_perception_truncated";
  fs::create_directories(dir);
  const fs::path ply = dir / "map.ply";
  {
    std::ofstream f(ply);
    f << "ply\nformat ascii 1.0\nelement vertex 100000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
    for (int i = 0; i < 10; ++i) f << i << " 0 0\n";
  }
  EXPECT_THROW(RunSegment(SegmentOptions{}, ply, nullptr, dir / "out"), InputError);
  EXPECT_FALSE(fs::exists(dir / "out" / "segments.ply"));
  fs::remove_all(dir);
}

TEST(SegmentRobustness, BadOptions) {
  SegmentOptions o;
  o.voxel_size = -1;
  EXPECT_THROW(o.Check(), InputError);
  o = SegmentOptions{};
  o.wall_normal_angle_deg = 95;
  EXPECT_THROW(Segment(o, {}), InputError);
  // `segment --rigidness 7` was accepted though rigidness is 1..3.
  for (int rigidness : {0, 4, 7}) {
    o = SegmentOptions{};
    o.csf.rigidness = rigidness;
    try {
      o.Check();
      ADD_FAILURE() << "rigidness " << rigidness << " accepted";
    } catch (const InputError& e) {
      EXPECT_EQ(std::string(e.what()), "csf.rigidness must be in [1, 3], got " + std::to_string(rigidness));
    }
  }
  o = SegmentOptions{};
  o.roof_band = std::numeric_limits<double>::infinity();
  EXPECT_THROW(o.Check(), InputError);
  for (double SegmentOptions::*field : {&SegmentOptions::voxel_size, &SegmentOptions::wall_min_fill,
                                        &SegmentOptions::column_min_height_ratio, &SegmentOptions::roof_band}) {
    o = SegmentOptions{};
    o.*field = std::nan("");
    EXPECT_THROW(o.Check(), InputError);
  }
}

// A --truth cloud whose label is stored wider and holds 300 used to vanish from the scores (as 44).
TEST(SegmentRobustness, TruthLabelOutOfRangeIsAnInputError) {
  const fs::path dir = fs::temp_directory_path() / "mavis_perception_truth_label";
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ofstream(dir / "truth.ply") << "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                                      "property float z\nproperty ushort label\nend_header\n0 0 0 1\n1 0 0 300\n";
  std::ofstream(dir / "map.ply") << "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                                    "property float z\nend_header\n0 0 0\n1 0 0\n";
  const fs::path truth = dir / "truth.ply";
  try {
    RunSegment(SegmentOptions{}, dir / "map.ply", &truth, dir / "out");
    ADD_FAILURE() << "label 300 accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("truth.ply: element 'vertex' row 1 property 'label' (ushort): value 300"),
              std::string::npos)
        << e.what();
  }
  EXPECT_FALSE(fs::exists(dir / "out" / "metrics.json"));
  fs::remove_all(dir);
}

// The stage's files: segments.ply with every point, instances.json, metrics.json from --truth.
TEST(SegmentStage, WritesOutputs) {
  const fs::path dir = fs::temp_directory_path() / "mavis_perception_stage";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const LabelledCloud hall = test::MakeHall(3);
  WriteCloud(dir / "map.ply", hall);
  const fs::path truth = dir / "map.ply";
  const nlohmann::json r = RunSegment(SegmentOptions{}, dir / "map.ply", &truth, dir / "out");
  const LabelledCloud seg = ReadCloud(dir / "out" / "segments.ply");
  EXPECT_EQ(seg.size(), hall.size());
  EXPECT_EQ(seg.label.size(), hall.size());
  const nlohmann::json instances = nlohmann::json::parse(std::ifstream(dir / "out" / "instances.json"));
  int columns = 0;
  for (const auto& in : instances["instances"]) {
    EXPECT_GT(in["points"].get<int>(), 0);
    columns += in["class"] == "column";
    if (in["class"] == "column") {
      EXPECT_TRUE(in.contains("axis"));
    }
  }
  EXPECT_EQ(columns, 4);
  EXPECT_TRUE(fs::exists(dir / "out" / "metrics.json"));
  EXPECT_EQ(r["metrics"]["column"]["f1"].get<double>(), 1.0);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mavis
