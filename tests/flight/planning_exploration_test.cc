#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

#include "core/error.h"
#include "flight/planning/exploration.h"

namespace mavis {
namespace {

// A 10 x 10 x 4 m room with one 0.8 m square column at its centre.
VoxelMap Room() {
  std::vector<Eigen::Vector3d> pts;
  for (int i = 0; i <= 100; ++i)
    for (int j = 0; j <= 100; ++j) {
      pts.emplace_back(-5 + 0.1 * i, -5 + 0.1 * j, 0.0);
      pts.emplace_back(-5 + 0.1 * i, -5 + 0.1 * j, 4.0);
    }
  for (int i = 0; i <= 100; ++i)
    for (int k = 0; k <= 40; ++k) {
      const double s = -5 + 0.1 * i, z = 0.1 * k;
      pts.emplace_back(s, -5, z), pts.emplace_back(s, 5, z), pts.emplace_back(-5, s, z), pts.emplace_back(5, s, z);
    }
  for (int i = 0; i <= 8; ++i)
    for (int k = 0; k <= 40; ++k) {
      const double s = -0.4 + 0.1 * i, z = 0.1 * k;
      pts.emplace_back(s, -0.4, z), pts.emplace_back(s, 0.4, z), pts.emplace_back(-0.4, s, z), pts.emplace_back(0.4, s, z);
    }
  return BuildWorldModel(pts, 0.1, 0.0);
}

// A 6 x 0.2 x 4 m wall instance whose free side is −y.
SiteInstance WallFacingMinusY(const Eigen::Vector3d& centre) {
  SiteInstance wall;
  wall.id = 201;
  wall.label = Label::kWall;
  wall.centre = centre;
  wall.normal = Eigen::Vector3d(0, -1, 0);
  wall.size = Eigen::Vector3d(6, 0.2, 4);
  return wall;
}

// A LiDAR in the room: rays on a sphere, marched against the true occupancy.
std::vector<Eigen::Vector3d> Scan(const VoxelMap& truth, const Eigen::Vector3d& origin) {
  std::vector<Eigen::Vector3d> returns;
  for (int e = -8; e <= 8; ++e)
    for (int a = 0; a < 72; ++a) {
      const double el = e * M_PI / 18, az = a * 2 * M_PI / 72;
      const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      for (double r = 0.1; r < 20; r += 0.05)
        if (truth.Get(Eigen::Vector3d(origin + r * d)) == VoxelState::kOccupied) {
          returns.push_back(origin + r * d);
          break;
        }
    }
  return returns;
}

TEST(Exploration, RateRisesAboveTauAfterVisitingTheGoals) {
  const VoxelMap truth = Room();
  SiteInstance column;
  column.id = 101;
  column.label = Label::kColumn;
  column.size = Eigen::Vector3d(0.8, 0.8, 4.0);
  ExplorationOptions options;
  const double d = 1.5, h_min = 0.8, h_max = 3.2;
  const Eigen::AlignedBox3d region = ExplorationRegion(column, d, h_min, h_max, options);
  VoxelMap task(0.1);
  EXPECT_EQ(ExplorationRate(task, region), 0.0);
  double alpha = 0.0;
  int attempt = 0;
  for (; attempt < 3 && alpha < options.tau; ++attempt) {
    const auto goals = ExplorationGoals(column, d, h_min, h_max, attempt, options);
    ASSERT_EQ(goals.size(), 4u);
    for (const auto& g : goals) {
      EXPECT_NEAR((g.head<2>() - column.centre.head<2>()).norm(), 0.4 * std::sqrt(2.0) + d, 1e-9);
      EXPECT_GE(g.z(), h_min);
      EXPECT_LE(g.z(), h_max);
      UpdateTaskMap(&task, g, Scan(truth, g), options);
    }
    alpha = ExplorationRate(task, region);
  }
  EXPECT_GE(alpha, options.tau) << "after " << attempt << " attempts";
}

TEST(Exploration, WallGoalsLieOnTheFreeSide) {
  const SiteInstance wall = WallFacingMinusY(Eigen::Vector3d(0, 4, 2));
  ExplorationOptions options;
  for (int attempt = 0; attempt < 3; ++attempt)
    for (const auto& g : ExplorationGoals(wall, 1.5, 0.8, 3.2, attempt, options)) EXPECT_LT(g.y(), 4 - 0.1 - 1.5);
  const Eigen::AlignedBox3d region = ExplorationRegion(wall, 1.5, 0.8, 3.2, options);
  EXPECT_NEAR(region.max().y(), 3.9, 1e-9);
  EXPECT_NEAR(region.min().y(), 3.9 - 1.5 - options.margin, 1e-9);
}

TEST(Exploration, CheckAndReplanDetoursAroundANewObstacle) {
  ScanPath path;
  for (int i = 0; i <= 10; ++i) path.waypoints.push_back({Eigen::Vector3d(0.5 * i, 0, 1.5), 0.0});
  std::vector<Eigen::Vector3d> pts;
  for (int j = -3; j <= 3; ++j)
    for (int k = -3; k <= 3; ++k) pts.emplace_back(2.25, 0.1 * j, 1.5 + 0.1 * k);
  const VoxelMap map = BuildWorldModel(pts, 0.1, 0.3);
  AStar astar;
  ASSERT_TRUE(CheckAndReplan(map, &path, &astar));
  for (std::size_t i = 1; i < path.waypoints.size(); ++i)
    EXPECT_FALSE(map.SegmentBlocked(path.waypoints[i - 1].position, path.waypoints[i].position));
  EXPECT_LT((path.waypoints.back().position - Eigen::Vector3d(5, 0, 1.5)).norm(), 1e-9);
}

TEST(Exploration, CheckAndReplanMovesBlockedWaypointsAndDropsBuriedOnes) {
  // A row of wall cells 1.5 m in front of y = 0, camera looking at the wall (+y).
  ScanPath path;
  path.distance = 1.5;
  path.footprint = {2.0, 1.5};
  for (int i = 0; i < 5; ++i) path.waypoints.push_back({Eigen::Vector3d(1.5 * i, -1.5, 1.5), M_PI / 2});
  std::vector<Eigen::Vector3d> pts;
  // A thin post right at waypoint 1 (movable), a 1.4 m block around waypoint 3 (not).
  for (int k = 0; k <= 20; ++k) pts.emplace_back(1.5, -1.5, 0.1 * k);
  for (int i = -7; i <= 7; ++i)
    for (int j = -7; j <= 7; ++j)
      for (int k = 0; k <= 30; k += 3) pts.emplace_back(4.5 + 0.1 * i, -1.5 + 0.1 * j, 0.1 * k);
  const VoxelMap map = BuildWorldModel(pts, 0.1, 0.3);
  ASSERT_TRUE(map.Blocked(path.waypoints[1].position));
  const Eigen::Vector3d before = path.waypoints[1].position;
  AStar astar;
  ReplanOptions options;
  int moved = -1, dropped = -1;
  CheckAndReplan(map, &path, &astar, options, &moved, &dropped);
  EXPECT_EQ(moved, 1);
  EXPECT_EQ(dropped, 1);
  // The moved waypoint (A* detour points sit on voxel centres, off z = 1.5): free, in its view
  // frame within the allowances, yaw kept.
  const auto it = std::find_if(path.waypoints.begin(), path.waypoints.end(), [](const ScanWaypoint& w) {
    return std::abs(w.position.x() - 1.5) < 1.0 && std::abs(w.position.z() - 1.5) < 1e-9;
  });
  ASSERT_NE(it, path.waypoints.end());
  EXPECT_FALSE(map.Blocked(it->position));
  EXPECT_NEAR(it->yaw, M_PI / 2, 1e-12);
  const Eigen::Vector3d offset = it->position - before;
  EXPECT_LE(std::abs(offset.x()), options.max_shift * path.footprint.width + 1e-9);
  EXPECT_LE(std::abs(offset.z()), 1e-9);  // the path's z range is one height
  EXPECT_GE(offset.y(), -options.max_farther * path.distance - 1e-9);
  EXPECT_LE(offset.y(), options.max_closer * path.distance + 1e-9);
  for (const ScanWaypoint& w : path.waypoints) EXPECT_FALSE(map.Blocked(w.position));
}

TEST(Exploration, CheckAndReplanDoesNotMoveWaypointsThroughAWall) {
  // A row along x in front of y = 0 ends at a partition (plane x = 6.3): the last waypoint sits just
  // behind it. The nearest free place lies on the far side; the reachable one is back on the row's side.
  ScanPath path;
  path.distance = 1.5;
  path.footprint = {3.0, 1.5};
  for (int i = 0; i < 4; ++i) path.waypoints.push_back({Eigen::Vector3d(1.5 * i, -1.5, 1.5), M_PI / 2});
  path.waypoints.push_back({Eigen::Vector3d(6.4, -1.5, 1.5), M_PI / 2});
  std::vector<Eigen::Vector3d> pts;
  for (int j = -40; j <= 10; ++j)
    for (int k = 0; k <= 30; ++k) pts.emplace_back(6.3, 0.1 * j, 0.1 * k);
  const VoxelMap map = BuildWorldModel(pts, 0.1, 0.3);
  ASSERT_TRUE(map.Blocked(path.waypoints.back().position));
  AStar astar;
  int moved = -1, dropped = -1;
  ASSERT_TRUE(CheckAndReplan(map, &path, &astar, {}, &moved, &dropped));
  EXPECT_EQ(moved, 1);
  EXPECT_EQ(dropped, 0);
  EXPECT_LT(path.waypoints.back().position.x(), 6.3);
}

TEST(Exploration, HiddenViewsSeeBehindClutterInFrontOfAWall) {
  // Wall face y = 0 (free side y < 0), 6 x 4 m; a 0.2 m high bar 0.3 m in front of it at z 2.4-2.6; the
  // path is one row at the bar's height, so the bar hides a strip of the face.
  const SiteInstance wall = WallFacingMinusY(Eigen::Vector3d(3, 0.1, 2));
  std::vector<Eigen::Vector3d> face, pts;
  for (int i = 0; i <= 60; ++i)
    for (int k = 0; k <= 40; ++k) face.emplace_back(0.1 * i, 0.0, 0.1 * k);
  pts = face;
  for (int i = 25; i <= 275; ++i)
    for (int k = 0; k <= 8; ++k) pts.emplace_back(0.02 * i, -0.3, 2.42 + 0.02 * k);
  const VoxelMap map = BuildWorldModel(pts, 0.1, 0.3);
  const Camera camera = Camera::Pinhole(1280, 960, 900, 900, 640, 480);
  ScanPath path;
  path.instance = wall.id;
  path.distance = 1.5;
  const CameraFov fov = FovFromIntrinsics(camera);
  path.footprint = FootprintAt(fov, path.distance);
  for (int i = 0; i <= 4; ++i) path.waypoints.push_back({Eigen::Vector3d(1 + 1.0 * i, -1.5, 2.5), M_PI / 2});
  const Eigen::Vector3d first = path.waypoints.front().position;
  // The wall's points: the strip the row sees (z 1.7-3.3 at D).
  std::vector<Eigen::Vector3d> band;
  for (const Eigen::Vector3d& p : face)
    if (p.z() >= 1.8 && p.z() <= 3.2) band.push_back(p);
  HiddenViewOptions options;
  int hidden = 0, recovered = 0;
  const int added = AddHiddenViews(map, wall, band, pts, fov, 0.8, 3.2, &path, options, &hidden, &recovered);
  EXPECT_GT(hidden, 0);
  EXPECT_GE(added, 1);
  EXPECT_GT(recovered, 0);
  EXPECT_LE(recovered, hidden);
  EXPECT_EQ(path.waypoints.size(), 5u + added);
  for (const ScanWaypoint& w : path.waypoints) {
    EXPECT_FALSE(map.Blocked(w.position));
    EXPECT_GE(w.position.z(), 0.8 - 1e-9);
    EXPECT_LE(w.position.z(), 3.2 + 1e-9);
    EXPECT_LE(-w.position.y(), options.max_depth * path.distance + 1e-9);
    const double turn = std::remainder(w.yaw - M_PI / 2, 2 * M_PI) * 180 / M_PI;
    EXPECT_TRUE(std::any_of(options.yaw_offsets_deg.begin(), options.yaw_offsets_deg.end(),
                            [turn](double a) { return std::abs(a - turn) < 1e-6; }))
        << turn;
  }
  // Without the bar the row sees the strip of the face in front of it whole: no view is added.
  std::vector<Eigen::Vector3d> strip;
  for (const Eigen::Vector3d& p : face)
    if (p.x() >= 1 && p.x() <= 5 && p.z() >= 2.0 && p.z() <= 3.0) strip.push_back(p);
  ScanPath plain = path;
  plain.waypoints.resize(0);
  for (int i = 0; i <= 4; ++i) plain.waypoints.push_back({Eigen::Vector3d(1 + 1.0 * i, -1.5, 2.5), M_PI / 2});
  const VoxelMap bare = BuildWorldModel(face, 0.1, 0.3);
  EXPECT_EQ(AddHiddenViews(bare, wall, strip, face, fov, 0.8, 3.2, &plain, options, &hidden, &recovered), 0);
  EXPECT_EQ(hidden, 0);
  EXPECT_EQ(plain.waypoints.size(), 5u);
  EXPECT_LT((plain.waypoints.front().position - first).norm(), 1e-12);
}

TEST(Exploration, TurnedViewsSeeBehindAPostCloseToTheWall) {
  // A 0.3 m wide post 0.1 m in front of the face (y = 0, free side y < 0): the face beside its centre line
  // is seen only by rays more than 57° off the normal, outside a camera facing the wall (35° half field of
  // view), so only views turned along the wall see it.
  const SiteInstance wall = WallFacingMinusY(Eigen::Vector3d(3, 0.1, 2));
  std::vector<Eigen::Vector3d> face, pts;
  for (int i = 0; i <= 60; ++i)
    for (int k = 0; k <= 40; ++k) face.emplace_back(0.1 * i, 0.0, 0.1 * k);
  pts = face;
  for (int i = 0; i <= 15; ++i)
    for (int k = 0; k <= 200; ++k)
      for (double y : {-0.08, -0.1, -0.12}) pts.emplace_back(2.85 + 0.02 * i, y, 0.02 * k);
  const VoxelMap map = BuildWorldModel(pts, 0.1, 0.3);
  const CameraFov fov = FovFromIntrinsics(Camera::Pinhole(1280, 960, 900, 900, 640, 480));
  ScanPath path;
  path.instance = wall.id;
  path.distance = 1.5;
  path.footprint = FootprintAt(fov, path.distance);
  for (int i = 0; i <= 4; ++i) path.waypoints.push_back({Eigen::Vector3d(1 + 1.0 * i, -1.5, 2.0), M_PI / 2});
  // The wall's points: the strip the row sees (z 1.2-2.8 at D), the post aside.
  std::vector<Eigen::Vector3d> strip;
  for (const Eigen::Vector3d& p : face)
    if (p.z() >= 1.4 && p.z() <= 2.6) strip.push_back(p);
  int hidden = 0, recovered = 0;
  const int added = AddHiddenViews(map, wall, strip, pts, fov, 0.8, 3.2, &path, {}, &hidden, &recovered);
  EXPECT_GT(hidden, 0);
  EXPECT_GE(added, 1);
  EXPECT_GT(recovered, 0);
  int turned = 0;
  for (const ScanWaypoint& w : path.waypoints) turned += std::abs(std::remainder(w.yaw - M_PI / 2, 2 * M_PI)) > 0.1;
  EXPECT_EQ(turned, added);
  // Facing views only: nothing to add.
  HiddenViewOptions facing;
  facing.yaw_offsets_deg = {0.0};
  path.waypoints.resize(0);
  for (int i = 0; i <= 4; ++i) path.waypoints.push_back({Eigen::Vector3d(1 + 1.0 * i, -1.5, 2.0), M_PI / 2});
  EXPECT_EQ(AddHiddenViews(map, wall, strip, pts, fov, 0.8, 3.2, &path, facing, &hidden, &recovered), 0);
  EXPECT_GT(hidden, 0);
}

TEST(Exploration, HiddenViewOptionsRejectBadValues) {
  HiddenViewOptions o;
  o.yaw_offsets_deg = {};
  EXPECT_THROW(o.Check(), InputError);
  o.yaw_offsets_deg = {95.0};
  EXPECT_THROW(o.Check(), InputError);
  o = HiddenViewOptions();
  o.occluder_cell = 0;
  EXPECT_THROW(o.Check(), InputError);
}

}  // namespace
}  // namespace mavis
