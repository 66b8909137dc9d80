#include "capture/trajectory.h"

#include <gtest/gtest.h>

#include "core/error.h"

namespace mavis {
namespace {

TEST(TrajectoryTest, InterpolatesPosesAndDerivatives) {
  std::vector<double> times;
  std::vector<Rigid3d> poses;
  for (int k = 0; k <= 10; ++k) {
    times.push_back(0.5 * k);
    poses.emplace_back(Eigen::Quaterniond(Eigen::AngleAxisd(0.2 * k, Eigen::Vector3d::UnitZ())),
                       Eigen::Vector3d(2.0 * 0.5 * k, 1.0, 0.0));
  }
  const Trajectory trajectory(times, poses);
  EXPECT_LT((trajectory.Sample(1.5).translation - Eigen::Vector3d(3, 1, 0)).norm(), 1e-12);
  EXPECT_LT((trajectory.Sample(1.7).translation - Eigen::Vector3d(3.4, 1, 0)).norm(), 1e-12);
  EXPECT_NEAR(RotationAngleDeg(trajectory.Sample(1.75).rotation,
                               Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ()))), 0.0, 1e-9);
  EXPECT_LT((trajectory.Velocity(2.2) - Eigen::Vector3d(2, 0, 0)).norm(), 1e-9);
  EXPECT_LT(trajectory.Acceleration(2.2).norm(), 1e-9);
  EXPECT_LT((trajectory.AngularVelocity(2.2) - Eigen::Vector3d(0, 0, 0.4)).norm(), 1e-9);
  // Clamped outside.
  EXPECT_EQ(trajectory.Sample(-1).translation, poses.front().translation);
  EXPECT_EQ(trajectory.Sample(99).translation, poses.back().translation);
}

TEST(TrajectoryTest, RejectsBadInput) {
  EXPECT_THROW(Trajectory({}, {}), InputError);
  EXPECT_THROW(Trajectory({0.0, 0.0}, {Rigid3d(), Rigid3d()}), InputError);
  EXPECT_THROW(Trajectory({0.0}, {}), InputError);
}

TEST(TrajectoryTest, WaypointTimingStopsAtCornersAndKeepsTheSpeedLimit) {
  WaypointTiming timing;
  timing.speed = 1.5;
  const Trajectory t = TimeWaypoints({{0, 0, 2}, {10, 0, 2}, {10, 5, 2}}, timing);
  EXPECT_LT((t.Sample(t.end_time()).translation - Eigen::Vector3d(10, 5, 2)).norm(), 1e-9);
  double max_speed = 0;
  for (double s = t.start_time(); s < t.end_time(); s += 0.01) max_speed = std::max(max_speed, t.Velocity(s).norm());
  EXPECT_LE(max_speed, 1.5 * 1.02);
  EXPECT_GT(max_speed, 1.4);
  // Heading along the second leg: body x along +y.
  const Eigen::Vector3d x = t.Sample(t.end_time() - 1).rotation * Eigen::Vector3d::UnitX();
  EXPECT_GT(x.y(), 0.999);
}

}  // namespace
}  // namespace mavis
