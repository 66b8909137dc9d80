#include "capture/lidar.h"

#include <cmath>

#include <gtest/gtest.h>

#include "capture/rig.h"
#include "tests/capture/test_scenes.h"

namespace mavis {
namespace {

Site FloorOnly() {
  Site site;
  site.bounds_min = Eigen::Vector3d(-100, -100, 0);
  site.bounds_max = Eigen::Vector3d(100, 100, 10);
  site.materials = {testing::SolidMaterial("grey", {128, 128, 128})};
  testing::AddQuad(site, {-100, -100, 0}, {200, 0, 0}, {0, 200, 0}, Label::kGround, 1, 0);
  return site;
}

Trajectory Static(const Rigid3d& world_from_lidar) { return Trajectory({0.0, 10.0}, {world_from_lidar, world_from_lidar}); }

TEST(LidarTest, RangesOnAPlaneHaveTheSpecifiedNoise) {
  const Site site = FloorOnly();
  const Lidar lidar(site);
  // Upside down 2 m above the floor: the -7..52 degree band looks down.
  const Rigid3d pose(Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX())), Eigen::Vector3d(0, 0, 2));
  const LidarFrame frame = lidar.Scan(Static(pose), 0.0);
  ASSERT_GT(frame.size(), 10000u);
  EXPECT_EQ(frame.times.size(), frame.size());
  double sum = 0, sum2 = 0;
  for (std::size_t i = 0; i < frame.size(); ++i) {
    const Eigen::Vector3d p = frame.points[i].cast<double>();
    const Eigen::Vector3d dir_world = pose.rotation * p.normalized();
    const double truth = 2.0 / -dir_world.z();
    const double error = p.norm() - truth;
    sum += error, sum2 += error * error;
    EXPECT_EQ(frame.labels[i], static_cast<int>(Label::kGround));
    EXPECT_GE(frame.times[i], 0.0);
    EXPECT_LT(frame.times[i], 0.1);
  }
  const double mean = sum / frame.size(), stddev = std::sqrt(sum2 / frame.size() - mean * mean);
  EXPECT_NEAR(mean, 0.0, 0.001);
  EXPECT_NEAR(stddev, 0.02, 0.001);
  // 200 000 points/s at 10 Hz: one frame fires 20 000 rays; all in the FOV below the horizon hit.
  EXPECT_LE(frame.size(), 20000u);
}

TEST(LidarTest, EveryLabelIsTheLabelOfTheFaceHitAndLiesOnIt) {
  const Site site = testing::MakeHall();
  LidarOptions options;
  options.range_noise = 0.0;
  const Lidar lidar(site, options);
  // Rolled on its side (the survey mount) so floor, roof, walls and the column are in view.
  const Rigid3d pose = Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ())),
                               Eigen::Vector3d(8.5, 5, 2)) * BodyFromLidar(90.0);
  const LidarFrame frame = lidar.Scan(Static(pose), 0.0);
  ASSERT_GT(frame.size(), 15000u);
  std::set<int> labels_seen;
  for (std::size_t i = 0; i < frame.size(); ++i) {
    const std::uint32_t f = frame.faces[i];
    ASSERT_LT(f, site.mesh.faces.size());
    EXPECT_EQ(frame.labels[i], site.mesh.face_label[f]);
    EXPECT_EQ(frame.instances[i], site.mesh.face_instance[f]);
    // The point lies on the plane of that face.
    const auto& tri = site.mesh.faces[f];
    const Eigen::Vector3d a = site.mesh.vertices[tri[0]].cast<double>(), b = site.mesh.vertices[tri[1]].cast<double>(),
                          c = site.mesh.vertices[tri[2]].cast<double>();
    const Eigen::Vector3d n = (b - a).cross(c - a).normalized();
    const Eigen::Vector3d x = pose * frame.points[i].cast<double>();
    EXPECT_LT(std::abs(n.dot(x - a)), 1e-3) << "point " << i;
    labels_seen.insert(frame.labels[i]);
  }
  // Floor, roof, walls and the column are all in view.
  EXPECT_EQ(labels_seen.size(), 4u);
}

TEST(LidarTest, PatternDoesNotRepeatAndFillsTheFieldOfView) {
  const Site site = testing::MakeHall();
  const Lidar lidar(site);
  double min_el = 90, max_el = -90;
  for (std::uint64_t i = 0; i < 20000; ++i) {
    const Eigen::Vector3f a = lidar.Direction(i), b = lidar.Direction(i + 20000);
    EXPECT_GT((a - b).norm(), 1e-4f);
    const double el = std::asin(a.z()) * 180 / M_PI;
    min_el = std::min(min_el, el), max_el = std::max(max_el, el);
  }
  EXPECT_NEAR(min_el, -7.0, 0.1);
  EXPECT_NEAR(max_el, 52.0, 0.1);
}

TEST(LidarTest, MotionDistortsAFrameAndPerPointTimesUndoIt) {
  const Site site = FloorOnly();
  LidarOptions options;
  options.range_noise = 0.0;
  const Lidar lidar(site, options);
  // Climbing at 2 m/s while upside down over the floor.
  const Eigen::Quaterniond q(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()));
  const Trajectory path({0.0, 1.0}, {Rigid3d(q, {0, 0, 2}), Rigid3d(q, {0, 0, 4})});
  const LidarFrame frame = lidar.Scan(path, 0.0);
  double worst_deskewed = 0, worst_start_pose = 0;
  const Rigid3d start = path.Sample(0.0);
  for (std::size_t i = 0; i < frame.size(); ++i) {
    worst_deskewed = std::max(worst_deskewed, std::abs((path.Sample(frame.times[i]) * frame.points[i].cast<double>()).z()));
    worst_start_pose = std::max(worst_start_pose, std::abs((start * frame.points[i].cast<double>()).z()));
  }
  EXPECT_LT(worst_deskewed, 1e-4);
  EXPECT_GT(worst_start_pose, 0.15);  // ~2 m/s x 0.1 s
}

TEST(LidarTest, FramesRoundTripThroughPly) {
  const Site site = testing::MakeHall();
  const Lidar lidar(site);
  const LidarFrame frame = lidar.Scan(Static(Rigid3d(Eigen::Quaterniond::Identity(), {5, 5, 2})), 0.3);
  const auto path = std::filesystem::temp_directory_path() / "mavis_lidar_frame_test.ply";
  WriteLidarFrame(path, frame);
  const LidarFrame back = ReadLidarFrame(path);
  std::filesystem::remove(path);
  ASSERT_EQ(back.size(), frame.size());
  EXPECT_NEAR(back.start_time, 0.3, 1e-9);
  EXPECT_NEAR(back.end_time, 0.4, 1e-9);
  for (std::size_t i = 0; i < frame.size(); i += 97) {
    EXPECT_EQ(back.points[i], frame.points[i]);
    EXPECT_EQ(back.times[i], frame.times[i]);
    EXPECT_EQ(back.labels[i], frame.labels[i]);
    EXPECT_EQ(back.instances[i], frame.instances[i]);
  }
}

}  // namespace
}  // namespace mavis
