// The shared voxel key: packing round trip and order, the paper's hash, the fixed voxel table.
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "core/voxel.h"

namespace mavis {
namespace {

TEST(VoxelKeyTest, RoundTripsAndIsNeverZero) {
  std::mt19937_64 rng(4);
  std::uniform_int_distribution<int> axis(-(1 << 20), (1 << 20) - 1);
  for (int i = 0; i < 10000; ++i) {
    const Eigen::Vector3i l(axis(rng), axis(rng), axis(rng));
    const std::uint64_t key = VoxelKey(l);
    EXPECT_NE(key, kNoVoxelKey);
    EXPECT_EQ(VoxelIndexOfKey(key), l);
    EXPECT_EQ(VoxelKey(l.x(), l.y(), l.z()), key);
  }
  EXPECT_EQ(VoxelIndexOfKey(VoxelKey(Eigen::Vector3i(-(1 << 20), (1 << 20) - 1, 0))), Eigen::Vector3i(-(1 << 20), (1 << 20) - 1, 0));
}

TEST(VoxelKeyTest, SortsByZThenYThenX) {
  EXPECT_LT(VoxelKey(5, 5, -1), VoxelKey(-5, -5, 0));
  EXPECT_LT(VoxelKey(5, -1, 0), VoxelKey(-5, 0, 0));
  EXPECT_LT(VoxelKey(-1, 0, 0), VoxelKey(0, 0, 0));
}

TEST(VoxelKeyTest, HashIsThePapersFormula) {
  const Eigen::Vector3i l(3, -2, 7);
  const std::uint64_t expected = std::uint64_t(3) + std::uint64_t(std::int64_t(-2)) * 73856093ull +
                                 std::uint64_t(7) * 73856093ull * 83492791ull;
  EXPECT_EQ(VoxelHash(l), expected);
  for (int bits : {1, 10, 20}) EXPECT_LT(VoxelBucket(l, bits), std::size_t{1} << bits);
}

TEST(VoxelTableTest, FindsEveryVoxelAndNoOther) {
  std::mt19937_64 rng(8);
  std::uniform_int_distribution<int> axis(-50, 50);
  std::vector<Eigen::Vector3i> voxels;
  for (int i = 0; i < 3000; ++i) voxels.emplace_back(axis(rng), axis(rng), axis(rng));
  const VoxelTable table(voxels);
  for (std::size_t i = 0; i < voxels.size(); ++i) {
    const int id = table.Find(voxels[i]);
    ASSERT_GE(id, 0);
    EXPECT_EQ(voxels[id], voxels[i]);  // a repeated voxel keeps its first position
    EXPECT_LE(id, static_cast<int>(i));
  }
  EXPECT_EQ(table.Find(Eigen::Vector3i(1000, 0, 0)), -1);
  EXPECT_EQ(VoxelTable().Find(Eigen::Vector3i::Zero()), -1);
  EXPECT_EQ(VoxelTable(std::vector<Eigen::Vector3i>{}).Find(Eigen::Vector3i::Zero()), -1);
}

}  // namespace
}  // namespace mavis
