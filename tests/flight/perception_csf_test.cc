#include <cmath>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "core/error.h"
#include "flight/perception/csf.h"

namespace mavis {
namespace {

CsfOptions Options() {
  CsfOptions o;
  o.damping = 0.0;
  return o;
}

TEST(Csf, GravityIsAVerletStep) {
  const CsfOptions o = Options();
  Cloth cloth(o, {0, 0}, 3, 3, 10.0);
  const double step = o.gravity * o.time_step * o.time_step;
  cloth.ApplyGravity();
  EXPECT_NEAR(cloth.height[4], 10.0 - step, 1e-12);
  cloth.ApplyGravity();  // velocity carries over: h2 = h1 + (h1 - h0) - step
  EXPECT_NEAR(cloth.height[4], 10.0 - 3 * step, 1e-12);
  cloth.movable[4] = 0;
  const double before = cloth.height[4];
  cloth.ApplyGravity();
  EXPECT_EQ(cloth.height[4], before);  // fixed particles do not fall
}

TEST(Csf, SpringClosesTheGapByRigidness) {
  CsfOptions o = Options();
  o.rigidness = 3;
  Cloth cloth(o, {0, 0}, 2, 1, 0.0);
  cloth.height = {0.0, 1.0};
  cloth.movable = {0, 1};
  cloth.SatisfyConstraints();
  EXPECT_NEAR(cloth.height[1], 1.0 - (1.0 - std::pow(0.5, 3)), 1e-12);
  EXPECT_EQ(cloth.height[0], 0.0);
  cloth.height = {0.0, 1.0};
  cloth.movable = {1, 1};
  cloth.SatisfyConstraints();  // both move, half each
  EXPECT_NEAR(cloth.height[0], 0.5 * 0.875, 1e-12);
  EXPECT_NEAR(cloth.height[1], 1.0 - 0.5 * 0.875, 1e-12);
  o.rigidness = 1;
  Cloth soft(o, {0, 0}, 2, 1, 0.0);
  soft.height = {0.0, 1.0};
  soft.movable = {0, 1};
  soft.SatisfyConstraints();
  EXPECT_NEAR(soft.height[1], 0.5, 1e-12);  // less rigid cloth follows steeper terrain
}

TEST(Csf, CollisionStopsParticlesOnTheSurface) {
  Cloth cloth(Options(), {0, 0}, 3, 1, 0.0);
  cloth.SetSurface({1.0, Cloth::kNoSurface, -1.0});
  EXPECT_DOUBLE_EQ(cloth.surface[1], 0.0);  // empty cell filled from its row neighbours
  cloth.height = {0.5, 0.5, 0.5};
  cloth.Collide();
  EXPECT_DOUBLE_EQ(cloth.height[0], 1.0);
  EXPECT_EQ(cloth.movable[0], 0);
  EXPECT_EQ(cloth.movable[1], 1);  // above its surface: still falling
  EXPECT_EQ(cloth.movable[2], 1);
  EXPECT_DOUBLE_EQ(cloth.height[2], 0.5);
}

TEST(Csf, SlopeSmoothingFollowsContinuousSurfacesOnly) {
  Cloth cloth(Options(), {0, 0}, 5, 1, 0.0);
  cloth.SetSurface({0.0, -0.2, -0.4, -2.0, -2.1});
  cloth.height = {0.0, 0.0, 0.0, 0.0, 0.0};
  cloth.movable = {0, 1, 1, 1, 1};
  cloth.SmoothSlopes();
  EXPECT_EQ(cloth.movable[1], 0);
  EXPECT_EQ(cloth.movable[2], 0);
  EXPECT_DOUBLE_EQ(cloth.height[2], -0.4);
  EXPECT_EQ(cloth.movable[3], 1);  // a 1.6 m drop is not a slope
  EXPECT_EQ(cloth.movable[4], 1);
}

// Floor at 0 with a point at 0.3 m and one at 0.7 m over it.
TEST(Csf, ClassThresholdSeparatesGround) {
  std::vector<Eigen::Vector3f> points;
  for (float x = 0; x <= 5; x += 0.1f) {
    for (float y = 0; y <= 5; y += 0.1f) points.emplace_back(x, y, 0.0f);
  }
  points.emplace_back(2.5f, 2.5f, 0.3f);
  points.emplace_back(2.5f, 2.6f, 0.7f);
  points.emplace_back(std::nanf(""), 1.0f, 0.0f);
  const CsfResult r = RunCsf(CsfOptions{}, points, true);
  const std::size_t n = points.size();
  for (std::size_t i = 0; i + 3 < n; ++i) ASSERT_TRUE(r.surface[i]) << i;
  EXPECT_TRUE(r.surface[n - 3]);
  EXPECT_FALSE(r.surface[n - 2]);
  EXPECT_FALSE(r.surface[n - 1]);
  EXPECT_NEAR(r.SurfaceZAt(2.5, 2.5), 0.0, 0.01);
}

// Lower floor, a 12 degree ramp, an upper level 1.5 m higher, a 1 m step down to a pit, and a
// 2 m high box: every floor point is ground, the top of the box is not.
TEST(Csf, MultiLevelFloorsAndRamps) {
  std::mt19937 rng(3);
  std::normal_distribution<float> noise(0.0f, 0.02f);
  std::vector<Eigen::Vector3f> points;
  std::vector<int> kind;  // 0 floor, 1 box top
  auto floor_z = [](float x) {
    if (x < 8) return 0.0f;
    if (x < 15) return (x - 8) * 1.5f / 7.0f;
    if (x < 22) return 1.5f;
    return 0.5f;
  };
  for (float x = 0; x < 30; x += 0.1f) {
    for (float y = 0; y < 10; y += 0.1f) {
      points.emplace_back(x, y, floor_z(x) + noise(rng));
      kind.push_back(0);
    }
  }
  for (float x = 3; x < 5; x += 0.1f) {
    for (float y = 3; y < 5; y += 0.1f) {
      points.emplace_back(x, y, 2.0f + noise(rng));
      kind.push_back(1);
    }
  }
  const CsfResult r = RunCsf(CsfOptions{}, points, true);
  std::size_t floor_ok = 0, floor_n = 0, top_ground = 0;
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (kind[i] == 0) floor_n++, floor_ok += r.surface[i];
    if (kind[i] == 1) top_ground += r.surface[i];
  }
  EXPECT_GE(static_cast<double>(floor_ok) / floor_n, 0.995);
  EXPECT_EQ(top_ground, 0u);
}

TEST(Csf, RoofIsTheFlippedProblem) {
  std::vector<Eigen::Vector3f> points;
  for (float x = 0; x <= 6; x += 0.1f) {
    for (float y = 0; y <= 6; y += 0.1f) points.emplace_back(x, y, 0.0f), points.emplace_back(x, y, 4.0f);
  }
  const CsfResult roof = RunCsf(CsfOptions{}, points, false);
  for (std::size_t i = 0; i < points.size(); ++i) ASSERT_EQ(roof.surface[i], points[i].z() > 2) << i;
  EXPECT_NEAR(roof.SurfaceZAt(3, 3), 4.0, 0.01);
}

TEST(Csf, EmptyAndBadOptions) {
  EXPECT_TRUE(RunCsf(CsfOptions{}, {}, true).surface.empty());
  const CsfResult nan = RunCsf(CsfOptions{}, {Eigen::Vector3f::Constant(std::nanf(""))}, true);
  ASSERT_EQ(nan.surface.size(), 1u);
  EXPECT_FALSE(nan.surface[0]);
  CsfOptions bad;
  bad.cloth_resolution = 0.0;
  EXPECT_THROW(bad.Check(), InputError);
  bad = CsfOptions{};
  bad.rigidness = 0;
  EXPECT_THROW(bad.Check(), InputError);
  bad.rigidness = 4;  // documented as 1 (steep terrain) .. 3 (flat floors)
  EXPECT_THROW(bad.Check(), InputError);
  bad.rigidness = 3;
  EXPECT_NO_THROW(bad.Check());
  // Distances and rates must be finite, not just positive.
  for (double CsfOptions::*field : {&CsfOptions::class_threshold, &CsfOptions::gravity, &CsfOptions::smoothing_height,
                                    &CsfOptions::min_level_area, &CsfOptions::convergence}) {
    bad = CsfOptions{};
    bad.*field = std::numeric_limits<double>::infinity();
    EXPECT_THROW(bad.Check(), InputError);
  }
}

}  // namespace
}  // namespace mavis
