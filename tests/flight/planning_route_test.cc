// Coarse-lattice A*, searches in a given box and PlanToGoal routes that leave the local box.
#include <gtest/gtest.h>

#include "flight/planning/astar.h"
#include "flight/planning/trajectory_optimizer.h"
#include "flight/planning/voxel_map.h"

namespace mavis {
namespace {

// A wall x = 1.0 m across y, z in [-3, 3] m, inflated by 0.2 m, with a doorway of `door`
// voxels in y starting at voxel `door_y` (z in [-3, 3]: the doorway is a slot).
VoxelMap WallWithDoor(int door_y, int door) {
  VoxelMap map(0.1);
  for (int y = -60; y <= 60; ++y)
    for (int z = -30; z <= 30; ++z)
      if (y < door_y || y >= door_y + door) map.Set(Eigen::Vector3i(10, y, z), VoxelState::kOccupied);
  map.Inflate(0.2);
  return map;
}

TEST(VoxelMap, ExtentHoldsEveryStoredVoxel) {
  VoxelMap map(0.1);
  EXPECT_TRUE(map.Extent().isEmpty());
  map.Set(Eigen::Vector3i(-3, 2, 0), VoxelState::kOccupied);
  map.Set(Eigen::Vector3i(5, -1, 4), VoxelState::kFree);
  const Eigen::AlignedBox3d box = map.Extent();
  EXPECT_TRUE(box.min().isApprox(Eigen::Vector3d(-0.3, -0.1, 0.0)));
  EXPECT_TRUE(box.max().isApprox(Eigen::Vector3d(0.6, 0.3, 0.5)));
  map.Clear();
  EXPECT_TRUE(map.Extent().isEmpty());
}

TEST(AStar, CoarseLatticeGoesAroundAWallThroughFreeCells) {
  VoxelMap map(0.1);
  for (int y = -20; y <= 20; ++y)
    for (int z = -20; z <= 20; ++z) map.Set(Eigen::Vector3i(10, y, z), VoxelState::kOccupied);
  map.Inflate(0.2);
  AStarOptions options;
  options.coarsening = 2;
  AStar coarse(options), fine;
  const Eigen::Vector3d start(0.02, 0.03, 0.01), goal(2.01, 0.02, 0.03);
  const AStarResult c = coarse.Search(map, start, goal), f = fine.Search(map, start, goal);
  ASSERT_TRUE(c.found);
  ASSERT_TRUE(f.found);
  EXPECT_LT(c.expansions, f.expansions);
  EXPECT_LT(c.length, 1.15 * f.length);
  EXPECT_EQ(c.path.front(), start);
  EXPECT_EQ(c.path.back(), goal);
  for (const auto& p : c.path) EXPECT_FALSE(map.Blocked(p));
}

TEST(AStar, CoarseLatticeClosesAMisalignedGapTheVoxelsPass) {
  // Free voxels y = 3, 4 in the doorway: no 2 × 2 × 2 cell fits (cells start at even voxels).
  const VoxelMap map = WallWithDoor(1, 6);
  ASSERT_FALSE(map.Blocked(Eigen::Vector3i(10, 3, 0)));
  ASSERT_TRUE(map.Blocked(Eigen::Vector3i(10, 2, 0)));
  ASSERT_TRUE(map.Blocked(Eigen::Vector3i(10, 5, 0)));
  AStarOptions options;
  options.search_margin = 1.0;
  options.coarsening = 2;
  const Eigen::Vector3d start(0.3, 0.35, 0.05), goal(1.7, 0.35, 0.05);
  EXPECT_FALSE(AStar(options).Search(map, start, goal).found);
  options.coarsening = 1;
  const AStarResult r = AStar(options).Search(map, start, goal);
  ASSERT_TRUE(r.found);
  for (const auto& p : r.path) EXPECT_FALSE(map.Blocked(p));
}

TEST(AStar, SearchesAGivenBoxBeyondTheMargin) {
  // The doorway is 4 m to the side: outside a 1 m margin, inside the given box.
  const VoxelMap map = WallWithDoor(40, 8);
  AStarOptions options;
  options.search_margin = 1.0;
  AStar astar(options);
  const Eigen::Vector3d start(0.0, 0.0, 0.05), goal(2.0, 0.0, 0.05);
  EXPECT_FALSE(astar.Search(map, start, goal).found);
  for (int k : {1, 2}) {
    const AStarResult r = astar.Search(map, start, goal, map.Extent(), k);
    ASSERT_TRUE(r.found) << k;
    EXPECT_GT(r.length, 8.0);
    for (std::size_t i = 1; i + 1 < r.path.size(); ++i) EXPECT_FALSE(map.Blocked(r.path[i]));
  }
}

TEST(TrajectoryOptimizer, PlanToGoalFindsADoorBeyondTheLocalBox) {
  // A closed box (x -0.5..2.5, y -10..10, z -1..1 m) split by a wall at x = 1 m whose only
  // doorway (y 8..8.8 m) lies beyond the local route box (start and goal + 6 m).
  VoxelMap map(0.1);
  for (int x = -5; x <= 25; ++x)
    for (int y = -100; y <= 100; ++y)
      for (int z = -10; z <= 10; ++z) {
        const bool shell = x == -5 || x == 25 || y == -100 || y == 100 || z == -10 || z == 10;
        if (shell || (x == 10 && (y < 80 || y >= 88))) map.Set(Eigen::Vector3i(x, y, z), VoxelState::kOccupied);
      }
  map.Inflate(0.2);
  TrajectoryOptimizer planner;
  TrajectoryStart start;
  start.position = Eigen::Vector3d(0.4, 0.0, 0.05);
  UniformBspline traj;
  TrajectoryStats stats;
  ASSERT_TRUE(planner.PlanToGoal(map, start, Eigen::Vector3d(1.6, 0.0, 0.05), &traj, &stats));
  EXPECT_FALSE(TrajectoryOptimizer::InCollision(map, traj));
  EXPECT_GT(stats.length, 15.0);
}

}  // namespace
}  // namespace mavis
