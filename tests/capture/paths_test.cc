#include "capture/paths.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "tests/capture/test_scenes.h"

namespace mavis {
namespace {

// The test hall's camera: 640 x 480, 70° horizontal FOV.
Camera OrbitCamera() { return Camera::Pinhole(640, 480, 457.0, 457.0, 319.5, 239.5); }

// Every pose keeps min_clearance and looks at the instance's axis.
void ExpectSafeAndFacing(const Trajectory& path, const SiteRaycaster& raycaster, const Eigen::Vector2d& axis,
                         double min_clearance) {
  for (const Rigid3d& world_from_cam : path.poses()) {
    const Eigen::Vector3d eye = world_from_cam.translation;
    EXPECT_GE(raycaster.Clearance(eye, 2.0), min_clearance) << "at " << eye.transpose();
    const Eigen::Vector3d axis_in_cam = world_from_cam.Inverse() * Eigen::Vector3d(axis.x(), axis.y(), eye.z());
    EXPECT_NEAR(axis_in_cam.x(), 0.0, 1e-6);
    EXPECT_GT(axis_in_cam.z(), 0.5);
  }
}

// Range of angles (radians, in (-π, π]) of the path's positions about `axis`.
double AngleSpan(const Trajectory& path, const Eigen::Vector2d& axis) {
  double lo = 10, hi = -10;
  for (const Rigid3d& p : path.poses()) {
    const double a = std::atan2(p.translation.y() - axis.y(), p.translation.x() - axis.x());
    lo = std::min(lo, a), hi = std::max(hi, a);
  }
  return hi - lo;
}

// The default orbit of `instance` in `site`, checked for clearance and facing `axis`.
Trajectory CheckedOrbit(const Site& site, int instance, const Eigen::Vector2d& axis) {
  const SiteRaycaster raycaster(site.mesh);
  OrbitOptions options;
  options.instance = instance;
  Trajectory path = OrbitPath(site, raycaster, OrbitCamera(), options);
  ExpectSafeAndFacing(path, raycaster, axis, options.min_clearance);
  return path;
}

TEST(OrbitPathTest, FreeColumnGetsTheFullCircle) {
  const Trajectory path = CheckedOrbit(testing::MakeHall(), 1, {10, 6});
  // Radius: half width 0.3 + the 1.5 m minimum distance, all the way round.
  for (const Rigid3d& p : path.poses()) {
    EXPECT_NEAR((p.translation.head<2>() - Eigen::Vector2d(10, 6)).norm(), 1.8, 1e-6);
  }
  EXPECT_GT(AngleSpan(path, {10, 6}), 6.2);
}

TEST(OrbitPathTest, ColumnNearClutterIsCircledCloser) {
  Site site = testing::MakeHall();
  // A 0.2 m post 2 m from the column's axis: the 1.8 m circle passes 0.2 m from it.
  testing::AddBoxColumn(site, 12.1f, 6.0f, 0.2f, 0.2f, 5.0f, 2, 2);
  const Trajectory path = CheckedOrbit(site, 1, {10, 6});
  const double radius = (path.poses().front().translation.head<2>() - Eigen::Vector2d(10, 6)).norm();
  EXPECT_LT(radius, 1.8 - 0.2);
  EXPECT_GE(radius, 0.3 + 0.7 * 1.5 - 1e-6);
}

TEST(OrbitPathTest, ColumnTouchingAWallGetsTheFreeArc) {
  Site site = testing::MakeHall();
  // A pilaster against the y = 0 wall.
  testing::AddBoxColumn(site, 6.0f, 0.3f, 0.6f, 0.6f, 5.0f, 2, 2);
  const Trajectory path = CheckedOrbit(site, 2, {6, 0.3});
  for (const Rigid3d& p : path.poses()) EXPECT_GT(p.translation.y(), 0.4);
  // The wall side is skipped, the free half is swept nearly end to end.
  EXPECT_GT(AngleSpan(path, {6, 0.3}), 140 * M_PI / 180);
  EXPECT_LT(AngleSpan(path, {6, 0.3}), M_PI);
  // Constant speed along the sweep: never faster than asked, the requested speed on average
  // (the chords cut the tight turn-arounds, so single steps there are slower).
  const auto& poses = path.poses();
  const auto& times = path.times();
  double length = 0;
  for (std::size_t k = 1; k < poses.size(); ++k) {
    const double step = (poses[k].translation - poses[k - 1].translation).norm();
    EXPECT_LT(step / (times[k] - times[k - 1]), 1.01 * OrbitOptions{}.speed);
    length += step;
  }
  EXPECT_NEAR(length / (times.back() - times.front()), OrbitOptions{}.speed, 0.02 * OrbitOptions{}.speed);
  // Demanding the whole circle is an input error.
  const SiteRaycaster raycaster(site.mesh);
  OrbitOptions options;
  options.instance = 2;
  options.min_arc_deg = 360;
  EXPECT_THROW(OrbitPath(site, raycaster, OrbitCamera(), options), InputError);
}

}  // namespace
}  // namespace mavis
