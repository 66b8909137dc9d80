#include <gtest/gtest.h>

#include "recon/synthetic.h"
#include "recon/triangulation.h"

namespace mavis {
namespace {

SyntheticSceneOptions SmallScene(double pixel_noise) {
  SyntheticSceneOptions o;
  o.rings = 2;
  o.cameras_per_ring = 16;
  o.num_points = 400;
  o.pixel_noise = pixel_noise;
  return o;
}

TEST(Triangulation, ExactWithTruePosesAndNoNoise) {
  SyntheticScene scene = MakeSyntheticScene(SmallScene(0.0));
  Reconstruction& rec = scene.reconstruction;
  for (std::size_t i = 0; i < rec.images.size(); ++i) rec.images[i].cam_from_world = scene.true_cam_from_world[i];
  UndistortKeypoints(rec);
  const TriangulationStats stats = TriangulatePoints({}, rec);
  EXPECT_EQ(stats.attempted, static_cast<int>(rec.points.size()));
  EXPECT_GT(stats.triangulated, 0.95 * stats.attempted);
  for (std::size_t p = 0; p < rec.points.size(); ++p) {
    if (!rec.points[p].triangulated) continue;
    EXPECT_LT((rec.points[p].xyz - scene.true_points[p]).norm(), 1e-6);
    EXPECT_EQ(rec.points[p].inliers.size(), rec.points[p].track.size());
  }
}

TEST(Triangulation, NoisyPixelsStayWithinMillimetres) {
  SyntheticScene scene = MakeSyntheticScene(SmallScene(0.5));
  Reconstruction& rec = scene.reconstruction;
  for (std::size_t i = 0; i < rec.images.size(); ++i) rec.images[i].cam_from_world = scene.true_cam_from_world[i];
  UndistortKeypoints(rec);
  TriangulatePoints({}, rec);
  std::vector<double> errors;
  for (std::size_t p = 0; p < rec.points.size(); ++p) {
    if (rec.points[p].triangulated) errors.push_back((rec.points[p].xyz - scene.true_points[p]).norm());
  }
  ASSERT_GT(errors.size(), rec.points.size() / 2);
  std::sort(errors.begin(), errors.end());
  EXPECT_LT(errors[errors.size() / 2], 0.003);
}

TEST(Triangulation, RejectsNarrowAngleAndOutliers) {
  // Two cameras 1 mm apart see a point 3 m away: far below the minimum angle.
  Reconstruction rec;
  rec.camera = Camera::Pinhole(640, 480, 500, 500, 320, 240);
  const Eigen::Vector3d x(0.1, -0.2, 3.0);
  for (double dx : {0.0, 0.001, 0.5}) {
    RefineImage im;
    im.cam_from_world = Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(-dx, 0, 0));
    im.keypoints.push_back(rec.camera.ImgFromCam(im.cam_from_world * x));
    rec.images.push_back(im);
  }
  UndistortKeypoints(rec);
  Point3D narrow;
  narrow.track = {{0, 0}, {1, 0}};
  EXPECT_FALSE(TriangulateTrack({}, rec, narrow));

  // A gross outlier in a three-view track is dropped, the rest triangulates.
  rec.images[1].keypoints[0] += Eigen::Vector2d(25.0, -10.0);
  UndistortKeypoints(rec);
  Point3D wide;
  wide.track = {{0, 0}, {1, 0}, {2, 0}};
  ASSERT_TRUE(TriangulateTrack({}, rec, wide));
  EXPECT_EQ(wide.inliers.size(), 2u);
  EXPECT_LT((wide.xyz - x).norm(), 1e-6);

  // Degenerate input.
  EXPECT_FALSE(TriangulateDlt({Rigid3d()}, {Eigen::Vector2d::Zero()}).has_value());
}

TEST(Triangulation, OptionsCheckNamesField) {
  TriangulationOptions o;
  o.min_angle_deg = -1;
  try {
    o.Check();
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("min_angle_deg"), std::string::npos);
  }
}

}  // namespace
}  // namespace mavis
