#include "core/camera.h"

#include <gtest/gtest.h>

#include "core/error.h"

namespace mavis {
namespace {

TEST(Camera, ProjectUnprojectRoundTripWithDistortion) {
  const Camera camera = Camera::OpenCV(640, 480, 500, 505, 320.5, 239.5, -0.28, 0.09, 0.001, -0.0005, -0.01);
  EXPECT_EQ(camera.model, CameraModel::kFullOpenCV);
  for (double u = 10; u < 640; u += 77) {
    for (double v = 10; v < 480; v += 53) {
      const Eigen::Vector3d ray = camera.CamFromImg({u, v});
      const Eigen::Vector2d back = camera.ImgFromCam(ray * 3.0);
      EXPECT_NEAR(back.x(), u, 1e-6);
      EXPECT_NEAR(back.y(), v, 1e-6);
    }
  }
}

TEST(Camera, PinholeProjectsThroughPrincipalPoint) {
  const Camera camera = Camera::Pinhole(640, 480, 400, 400, 320, 240);
  const Eigen::Vector2d p = camera.ImgFromCam({0.5, -0.25, 2.0});
  EXPECT_DOUBLE_EQ(p.x(), 320 + 400 * 0.25);
  EXPECT_DOUBLE_EQ(p.y(), 240 - 400 * 0.125);
}

TEST(Camera, SingleFocalModels) {
  const Camera camera{CameraModel::kSimpleRadial, 100, 80, {90, 50, 40, 0.01}};
  EXPECT_EQ(camera.fy(), 90);
  EXPECT_EQ(camera.cx(), 50);
  EXPECT_EQ(camera.distortion()[0], 0.01);
  camera.Check();
}

TEST(Camera, CheckRejectsBadParameters) {
  Camera camera = Camera::Pinhole(640, 480, 400, 400, 320, 240);
  camera.params.pop_back();
  EXPECT_THROW(camera.Check(), InputError);
  EXPECT_THROW(CameraModelFromName("FISHEYE_XYZ"), InputError);
  EXPECT_THROW(Camera::Pinhole(0, 480, 400, 400, 320, 240).Check(), InputError);
}

}  // namespace
}  // namespace mavis
