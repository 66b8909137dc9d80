#include <filesystem>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/fs.h"
#include "datasets/tum.h"
#include "flight/mission/plan_stage.h"

namespace mavis {
namespace {

std::vector<SiteInstance> Instances() {
  std::vector<SiteInstance> out(4);
  out[0].id = 1, out[0].label = Label::kGround, out[0].bbox_max = Eigen::Vector3d(20, 20, 0.0);
  out[1].id = 2, out[1].label = Label::kRoof, out[1].bbox_min = Eigen::Vector3d(-20, -20, 5.0);
  out[2].id = 101, out[2].label = Label::kColumn, out[2].centre = Eigen::Vector3d(8, 0, 0),
  out[2].size = Eigen::Vector3d(0.6, 0.6, 5);
  out[3].id = 201, out[3].label = Label::kWall, out[3].centre = Eigen::Vector3d(0, 6, 2.5),
  out[3].normal = Eigen::Vector3d(0, -1, 0), out[3].size = Eigen::Vector3d(8, 0.3, 5);
  return out;
}

TEST(PlanStage, PlansEveryInstanceAndWritesPaths) {
  const Camera camera = Camera::Pinhole(1280, 960, 900, 900, 640, 480);
  PlanOptions options;
  options.has_start = true;
  options.start = Eigen::Vector3d(0, 0, 1.5);
  // World model: the column's surface, so transit and Check&Replan see it.
  std::vector<Eigen::Vector3d> points;
  for (int k = 0; k <= 50; ++k)
    for (int i = 0; i <= 6; ++i)
      for (double y : {-0.3, 0.3}) points.emplace_back(7.7 + 0.1 * i, y, 0.1 * k), points.emplace_back(8 + y, -0.3 + 0.1 * i, 0.1 * k);
  const VoxelMap world = BuildWorldModel(points, 0.1, 0.3);
  const MissionPlan plan = PlanMission(Instances(), camera, {}, world, {}, 0.0, 5.0, options);
  ASSERT_EQ(plan.instances.size(), 2u);
  EXPECT_NEAR(plan.h_min, 0.8, 1e-12);
  EXPECT_NEAR(plan.h_max, 4.4, 1e-12);
  // The wall is nearer the start than the column: visited first.
  EXPECT_EQ(plan.instances[0].instance.id, 201);
  for (const InstancePlan& p : plan.instances) {
    EXPECT_FALSE(p.path.waypoints.empty());
    for (const ScanWaypoint& w : p.path.waypoints) EXPECT_FALSE(world.Blocked(w.position));
    EXPECT_TRUE(p.transit_found);
  }
  const std::filesystem::path out = std::filesystem::temp_directory_path() / "mavis_plan_stage_test";
  std::filesystem::remove_all(out);
  WritePlan(plan, camera, options, out);
  const nlohmann::json j = nlohmann::json::parse(ReadTextFile(out / "plan.json"));
  ASSERT_EQ(j["order"].size(), 2u);
  EXPECT_EQ(j["order"][0]["id"], 201);
  for (const auto& entry : j["order"]) {
    const std::vector<TimedPose> poses = ReadTum(out / entry["path"].get<std::string>());
    EXPECT_EQ(poses.size(), entry["waypoints"].get<std::size_t>());
    // Timestamps advance at the scan speed at least, slower where a turn takes longer.
    for (std::size_t i = 1; i < poses.size(); ++i) EXPECT_GT(poses[i].timestamp, poses[i - 1].timestamp);
    EXPECT_GE(poses.back().timestamp * options.scan_speed, entry["scan_length"].get<double>() - 1e-6);
  }
  std::filesystem::remove_all(out);
}

// Two hidden views from one spot (turned +35° and −35°) once got one timestamp, which a TUM
// reader refuses: the turn now takes yaw / yaw_rate.
TEST(PlanStage, ATurnOnTheSpotTakesTime) {
  MissionPlan plan;
  InstancePlan p;
  p.instance.id = 203;
  ScanWaypoint a, b, c;
  a.position = b.position = Eigen::Vector3d(1, 2, 1.5);
  c.position = Eigen::Vector3d(2, 2, 1.5);
  a.yaw = 0.6, b.yaw = -0.6, c.yaw = -0.6;
  p.path.waypoints = {a, b, c};
  plan.instances.push_back(p);
  PlanOptions options;
  const std::filesystem::path out = std::filesystem::temp_directory_path() / "mavis_plan_turn_test";
  std::filesystem::remove_all(out);
  WritePlan(plan, DefaultPlanCamera(), options, out);
  const std::vector<TimedPose> poses = ReadTum(out / "paths" / "203.tum");
  ASSERT_EQ(poses.size(), 3u);
  EXPECT_NEAR(poses[1].timestamp, 1.2 / options.yaw_rate, 1e-9);
  EXPECT_NEAR(poses[2].timestamp - poses[1].timestamp, 1.0 / options.scan_speed, 1e-9);
  std::filesystem::remove_all(out);
}

TEST(PlanStage, LocalSafeBandIgnoresARaisedFloorElsewhere) {
  // A 40 x 30 m floor at z 0 with a 1.2 m dock over x > 30, the roof at 7 m: the global band from the
  // extents starts at 2.0 m; a column far from the dock flies from 0.8 m, one beside it from 2.0 m.
  std::vector<SiteInstance> instances(2);
  instances[0].id = 1, instances[0].label = Label::kGround;
  instances[1].id = 2, instances[1].label = Label::kRoof;
  std::map<int, std::vector<Eigen::Vector3d>> points;
  for (int i = 0; i <= 80; ++i)
    for (int j = 0; j <= 60; ++j) {
      const double x = 0.5 * i, y = 0.5 * j;
      points[1].emplace_back(x, y, x > 30 ? 1.2 : 0.0);
      points[2].emplace_back(x, y, 7.0);
    }
  ScanPathOptions options;
  auto column_at = [](double x, double y) {
    SiteInstance c;
    c.id = 101, c.label = Label::kColumn;
    c.bbox_min = Eigen::Vector3d(x - 0.3, y - 0.3, 0), c.bbox_max = Eigen::Vector3d(x + 0.3, y + 0.3, 7);
    return c;
  };
  double h_min = 1.2 + options.ground_margin, h_max = 7.0 - options.roof_margin;
  LocalSafeBand(column_at(10, 15), 2.0, instances, points, options, &h_min, &h_max);
  EXPECT_NEAR(h_min, options.ground_margin, 1e-9);
  EXPECT_NEAR(h_max, 7.0 - options.roof_margin, 1e-9);
  h_min = 1.2 + options.ground_margin;
  LocalSafeBand(column_at(31, 15), 2.0, instances, points, options, &h_min, &h_max);
  EXPECT_NEAR(h_min, 1.2 + options.ground_margin, 1e-9);
  // No points near it: the global band.
  h_min = 1.2 + options.ground_margin;
  LocalSafeBand(column_at(100, 100), 2.0, instances, points, options, &h_min, &h_max);
  EXPECT_NEAR(h_min, 1.2 + options.ground_margin, 1e-9);
}

TEST(PlanStage, LocalSafeBandLeavesOutClutterMergedIntoTheRoof) {
  // The segmentation put a pipe run (z 6.2, a fifth of the roof points near the column) into the
  // roof instance: the band still reaches up to the roof plane, the world model avoids the pipe.
  std::vector<SiteInstance> instances(2);
  instances[0].id = 1, instances[0].label = Label::kGround;
  instances[1].id = 2, instances[1].label = Label::kRoof;
  std::map<int, std::vector<Eigen::Vector3d>> points;
  for (int i = 0; i <= 40; ++i)
    for (int j = 0; j <= 40; ++j) {
      const double x = 0.25 * i, y = 0.25 * j;
      points[1].emplace_back(x, y, 0.0);
      points[2].emplace_back(x, y, 7.0 + 0.01 * ((i + j) % 3 - 1));
      if (j % 5 == 0) points[2].emplace_back(x, y, 6.2);
    }
  ScanPathOptions options;
  SiteInstance c;
  c.id = 101, c.label = Label::kColumn;
  c.bbox_min = Eigen::Vector3d(4.7, 4.7, 0), c.bbox_max = Eigen::Vector3d(5.3, 5.3, 7);
  double h_min = 1.0, h_max = 5.0;
  LocalSafeBand(c, 2.0, instances, points, options, &h_min, &h_max);
  EXPECT_NEAR(h_min, options.ground_margin, 1e-9);
  EXPECT_NEAR(h_max, 6.99 - options.roof_margin, 1e-9);
}

TEST(PlanStage, RejectsAnEmptySafeBand) {
  double lo, hi;
  ScanPathOptions options;
  EXPECT_THROW(SafeBand({}, 0.0, 1.0, options, &lo, &hi), InputError);
}

}  // namespace
}  // namespace mavis
