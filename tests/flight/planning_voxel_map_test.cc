#include <cmath>
#include <map>
#include <queue>
#include <random>
#include <tuple>

#include <gtest/gtest.h>

#include "flight/planning/astar.h"
#include "flight/planning/voxel_map.h"

namespace mavis {
namespace {

// The paper's hash_Index itself is tested with the voxel key (tests/core/voxel_test.cc).
TEST(VoxelMap, IndexIsTheFloorOfPositionOverSize) {
  VoxelMap map(0.1);
  EXPECT_EQ(map.Index(Eigen::Vector3d(0.05, -0.05, 0.31)), Eigen::Vector3i(0, -1, 3));
}

TEST(VoxelMap, RoundTripsManyVoxelsThroughGrowth) {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> coord(-5000, 5000);
  VoxelMap map(0.1);
  std::vector<Eigen::Vector3i> keys;
  for (int i = 0; i < 20000; ++i) keys.emplace_back(coord(rng), coord(rng), coord(rng) / 10);
  for (std::size_t i = 0; i < keys.size(); ++i) map.Set(keys[i], static_cast<VoxelState>(i % 3));
  std::size_t distinct = 0;
  map.ForEach([&](const Eigen::Vector3i&, VoxelState) { ++distinct; });
  EXPECT_EQ(distinct, map.size());
  // Later writes win; check the last write of every key.
  std::map<std::tuple<int, int, int>, int> last;
  for (std::size_t i = 0; i < keys.size(); ++i) last[{keys[i].x(), keys[i].y(), keys[i].z()}] = i % 3;
  EXPECT_EQ(last.size(), map.size());
  for (const auto& [k, v] : last)
    EXPECT_EQ(map.Get(Eigen::Vector3i(std::get<0>(k), std::get<1>(k), std::get<2>(k))), static_cast<VoxelState>(v));
  EXPECT_EQ(map.Get(Eigen::Vector3i(9999, 9999, 9999)), VoxelState::kUnknown);
  // Centre maps back to the same index.
  for (int i = 0; i < 100; ++i) EXPECT_EQ(map.Index(map.Centre(keys[i])), keys[i]);
}

TEST(VoxelMap, InflationMarksTheBall) {
  VoxelMap map = BuildWorldModel({Eigen::Vector3d(0.05, 0.05, 0.05)}, 0.1, 0.3);
  EXPECT_EQ(map.Get(Eigen::Vector3i(0, 0, 0)), VoxelState::kOccupied);
  EXPECT_EQ(map.Get(Eigen::Vector3i(3, 0, 0)), VoxelState::kInflated);
  EXPECT_EQ(map.Get(Eigen::Vector3i(2, 2, 0)), VoxelState::kInflated);
  EXPECT_EQ(map.Get(Eigen::Vector3i(3, 1, 0)), VoxelState::kUnknown);
  EXPECT_TRUE(map.Blocked(Eigen::Vector3d(0.25, 0.05, 0.05)));
  EXPECT_FALSE(map.Blocked(Eigen::Vector3d(0.45, 0.05, 0.05)));
}

TEST(VoxelMap, AClosedMapHasNoRouteOutsideIt) {
  // A wall at x = 2 m across the whole extent of the map (y −0.5…4.5 m, z −0.5…2 m): the only
  // routes between its sides leave the mapped volume.
  VoxelMap map(0.1);
  for (int y = -5; y <= 45; ++y)
    for (int z = -5; z <= 20; ++z) map.Set(Eigen::Vector3i(20, y, z), VoxelState::kOccupied);
  map.Set(Eigen::Vector3i(0, 0, 0), VoxelState::kOccupied);
  map.Set(Eigen::Vector3i(40, 0, 0), VoxelState::kOccupied);
  AStar astar;
  const Eigen::Vector3d start(1.05, 2.05, 0.75), goal(3.05, 2.05, 0.75);
  EXPECT_TRUE(astar.Search(map, start, goal).found);
  map.CloseAtExtent();
  EXPECT_FALSE(astar.Search(map, start, goal).found);
  EXPECT_TRUE(map.Blocked(Eigen::Vector3d(1.05, 2.05, -0.65)));
  EXPECT_TRUE(map.Blocked(Eigen::Vector3d(1.05, 2.05, 2.15)));
  EXPECT_FALSE(map.Blocked(start));
  // An obstacle seen later is occupied and inflated, the closed bounds stay.
  map.AddObstacles({Eigen::Vector3d(1.05, 1.05, 0.75)}, 0.2);
  EXPECT_EQ(map.Get(Eigen::Vector3d(1.05, 1.05, 0.75)), VoxelState::kOccupied);
  EXPECT_EQ(map.Get(Eigen::Vector3d(1.25, 1.05, 0.75)), VoxelState::kInflated);
  EXPECT_FALSE(map.Blocked(Eigen::Vector3d(1.45, 1.05, 0.75)));
  EXPECT_TRUE(map.Blocked(Eigen::Vector3d(1.05, 2.05, 2.15)));
}

TEST(VoxelMap, RayCastingFreesTheRayAndMarksTheHit) {
  VoxelMap map(0.1);
  const Eigen::Vector3d origin(0.05, 0.05, 0.05), hit(1.23, 0.71, -0.38);
  map.InsertRay(origin, hit, true);
  EXPECT_EQ(map.Get(hit), VoxelState::kOccupied);
  for (int i = 0; i < 100; ++i) {
    const Eigen::Vector3d p = origin + (hit - origin) * (i / 100.0 * 0.95);
    if (map.Index(p) != map.Index(hit)) {
      EXPECT_EQ(map.Get(p), VoxelState::kFree) << i;
    }
  }
  // A later ray through the occupied voxel keeps it occupied.
  map.InsertRay(origin, origin + 2.0 * (hit - origin), false);
  EXPECT_EQ(map.Get(hit), VoxelState::kOccupied);
  const Eigen::AlignedBox3d box(Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0.29, 0.29, 0.29));
  EXPECT_EQ(map.CountInBox(box), 27u);
  EXPECT_GE(map.CountKnown(box), 1u);
}

// Dijkstra over the same 26-neighbourhood, for the optimality check.
double DijkstraLength(const VoxelMap& map, const Eigen::Vector3i& s, const Eigen::Vector3i& t, int lo, int hi) {
  const int n = hi - lo + 1;
  std::vector<double> dist(n * n * n, 1e18);
  auto id = [&](const Eigen::Vector3i& v) { return (v.x() - lo) + n * ((v.y() - lo) + n * (v.z() - lo)); };
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
  dist[id(s)] = 0;
  queue.push({0, id(s)});
  while (!queue.empty()) {
    auto [d, i] = queue.top();
    queue.pop();
    if (d > dist[i]) continue;
    const Eigen::Vector3i v(i % n + lo, (i / n) % n + lo, i / (n * n) + lo);
    if (v == t) return d * map.resolution();
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const Eigen::Vector3i w = v + Eigen::Vector3i(dx, dy, dz);
          if (w == v || (w.array() < lo).any() || (w.array() > hi).any() || map.Blocked(w)) continue;
          const double nd = d + std::sqrt(static_cast<double>(dx * dx + dy * dy + dz * dz));
          if (nd < dist[id(w)] - 1e-12) {
            dist[id(w)] = nd;
            queue.push({nd, id(w)});
          }
        }
  }
  return -1;
}

TEST(AStar, OptimalOnSmallRandomGrids) {
  std::mt19937 rng(5);
  AStarOptions options;
  options.search_margin = 0.0;
  for (int trial = 0; trial < 30; ++trial) {
    VoxelMap map(0.1);
    // Random blocks inside [0, 11]^3; the search box is exactly that cube.
    for (int i = 0; i < 300; ++i) map.Set(Eigen::Vector3i(rng() % 12, rng() % 12, rng() % 12), VoxelState::kOccupied);
    const Eigen::Vector3i s(0, 0, 0), t(11, 11, 11);
    map.Set(s, VoxelState::kFree);
    map.Set(t, VoxelState::kFree);
    AStar astar(options);
    const AStarResult r = astar.Search(map, map.Centre(s), map.Centre(t));
    const double expected = DijkstraLength(map, s, t, 0, 11);
    ASSERT_EQ(r.found, expected >= 0) << trial;
    if (!r.found) continue;
    EXPECT_NEAR(r.length, expected, 1e-6) << trial;
    for (const auto& p : r.path) EXPECT_FALSE(map.Blocked(p));
  }
}

TEST(AStar, GoesAroundAWallAndReusesItsBuffers) {
  VoxelMap map(0.1);
  for (int y = -20; y <= 20; ++y)
    for (int z = -20; z <= 20; ++z) map.Set(Eigen::Vector3i(10, y, z), VoxelState::kOccupied);
  map.Inflate(0.2);
  AStar astar;
  for (int k = 0; k < 3; ++k) {
    const AStarResult r = astar.Search(map, Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(2, 0, 0));
    ASSERT_TRUE(r.found);
    EXPECT_GT(r.length, 4.0);
    for (const auto& p : r.path) EXPECT_FALSE(map.Blocked(p));
    const auto short_path = ShortcutPath(map, r.path);
    EXPECT_LE(short_path.size(), r.path.size());
    for (std::size_t i = 1; i < short_path.size(); ++i) EXPECT_FALSE(map.SegmentBlocked(short_path[i - 1], short_path[i]));
  }
  // A blocked goal fails; a blocked start escapes.
  EXPECT_FALSE(astar.Search(map, Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1.05, 0, 0)).found);
  EXPECT_TRUE(astar.Search(map, Eigen::Vector3d(0.85, 0.0, 0.0), Eigen::Vector3d(0, 0, 0)).found);
}

}  // namespace
}  // namespace mavis
