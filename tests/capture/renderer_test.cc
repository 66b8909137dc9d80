#include "capture/renderer.h"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "tests/capture/test_scenes.h"
#include "tests/float_environment.h"

namespace mavis {
namespace {

#define MAKE_RENDERER_OR_SKIP(var, ...)                           \
  std::unique_ptr<Renderer> var;                                  \
  try {                                                           \
    var = std::make_unique<Renderer>(__VA_ARGS__);                \
  } catch (const RenderContextError& e) {                         \
    GTEST_SKIP() << "no EGL/OpenGL context: " << e.what();        \
  }

Rigid3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d world_from_cam_r;
  world_from_cam_r << x, y, z;
  return Rigid3d(Eigen::Quaterniond(world_from_cam_r), eye).Inverse();
}

// Rendering must not leave flush-to-zero or denormals-are-zero behind in the calling thread or
// the pool: a later stage in the same process (the splat trainer) would compute differently
// than when run alone.
TEST(RendererTest, LeavesTheFloatingPointEnvironmentAlone) {
  const std::set<unsigned> before = test::FloatEnvironments();
  Site site;
  site.bounds_min = Eigen::Vector3d(-5, -5, 0);
  site.bounds_max = Eigen::Vector3d(5, 5, 5);
  site.materials = {testing::SolidMaterial("white", {255, 255, 255})};
  testing::AddQuad(site, {-5, 3, -2}, {10, 0, 0}, {0, 0, 8}, Label::kWall, -1, 0);
  {
    MAKE_RENDERER_OR_SKIP(renderer, site, Camera::Pinhole(64, 48, 50, 50, 32, 24), RenderOptions());
    renderer->RenderImage({LookAt({0.1, 0.0, 1.5}, {0.0, 3.0, 1.5})}, 1);
    EXPECT_EQ(test::FloatEnvironments(), before) << "after rendering";
  }
  EXPECT_EQ(test::FloatEnvironments(), before) << "after the renderer is gone";
}

// A black wall with small white squares at known positions; the lamps are off.
TEST(RendererTest, MarkerProjectsWhereTheCameraModelSays) {
  Site site;
  site.bounds_min = Eigen::Vector3d(-5, -5, 0);
  site.bounds_max = Eigen::Vector3d(5, 5, 5);
  site.materials = {testing::SolidMaterial("black", {0, 0, 0}), testing::SolidMaterial("white", {255, 255, 255})};
  testing::AddQuad(site, {-5, 3, -2}, {10, 0, 0}, {0, 0, 8}, Label::kWall, -1, 0);
  std::vector<Eigen::Vector3d> markers;
  const float s = 0.06f;
  for (double x : {-1.4, -0.3, 0.6, 1.5}) {
    for (double z : {0.6, 1.5, 2.4}) {
      const Eigen::Vector3d c(x, 2.99, z);
      markers.push_back(c);
      testing::AddQuad(site, Eigen::Vector3f(c.x() - s / 2, c.y(), c.z() - s / 2), {s, 0, 0}, {0, 0, s}, Label::kOther,
                       -1, 1);
    }
  }
  const Camera camera = Camera::OpenCV(640, 480, 500, 505, 321.3, 238.7, -0.28, 0.09, 0.0012, -0.0008, -0.01);
  RenderOptions options;
  options.ambient = 1.0;
  options.lamp_power = 0.0;
  options.vignetting = 0.0;
  options.noise = false;
  options.render_scale = 1.25;  // resampling margin; the default 1.0 measures 0.098 px worst here
  MAKE_RENDERER_OR_SKIP(renderer, site, camera, options);
  const Rigid3d cam_from_world = LookAt({0.1, 0.0, 1.5}, {0.0, 3.0, 1.5});
  const cv::Mat image = renderer->RenderImage({cam_from_world}, 1);
  cv::Mat gray;
  cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
  int checked = 0;
  double worst = 0;
  for (const Eigen::Vector3d& m : markers) {
    // The image of a square is not centred on the image of its centre (perspective, distortion):
    // predict the area centroid of its projection by integrating over small cells through ImgFromCam.
    constexpr int kCells = 40;
    double area = 0;
    Eigen::Vector2d weighted = Eigen::Vector2d::Zero();
    auto project = [&](int i, int j) {
      const Eigen::Vector3d x(m.x() - s / 2 + s * i / kCells, m.y(), m.z() - s / 2 + s * j / kCells);
      return camera.ImgFromCam(cam_from_world * x);
    };
    for (int i = 0; i < kCells; ++i) {
      for (int j = 0; j < kCells; ++j) {
        const Eigen::Vector2d a = project(i, j), b = project(i + 1, j), c = project(i + 1, j + 1), d = project(i, j + 1);
        const double cell = 0.5 * std::abs((b - a).x() * (d - a).y() - (b - a).y() * (d - a).x() +
                                           (d - c).x() * (b - c).y() - (d - c).y() * (b - c).x());
        area += cell;
        weighted += cell * (a + b + c + d) / 4;
      }
    }
    const Eigen::Vector2d predicted = weighted / area;
    EXPECT_LT((predicted - camera.ImgFromCam(cam_from_world * m)).norm(), 0.5);
    if (predicted.x() < 16 || predicted.y() < 16 || predicted.x() > 624 || predicted.y() > 464) continue;
    // Intensity centroid in linear signal (undo the 2.2 gamma) around the prediction.
    double sum = 0, su = 0, sv = 0;
    for (int v = int(predicted.y()) - 14; v <= int(predicted.y()) + 14; ++v) {
      for (int u = int(predicted.x()) - 14; u <= int(predicted.x()) + 14; ++u) {
        const double w = std::pow(gray.at<std::uint8_t>(v, u) / 255.0, 2.2);
        sum += w, su += w * u, sv += w * v;
      }
    }
    ASSERT_GT(sum, 0.5) << "marker at " << m.transpose() << " not visible";
    const Eigen::Vector2d measured(su / sum, sv / sum);
    worst = std::max(worst, (measured - predicted).norm());
    EXPECT_LT((measured - predicted).norm(), 0.1) << "marker " << m.transpose() << " predicted " << predicted.transpose()
                                                  << " measured " << measured.transpose();
    ++checked;
  }
  EXPECT_GE(checked, 10);
  RecordProperty("worst_error_px", std::to_string(worst));
  std::printf("worst marker error %.4f px over %d markers\n", worst, checked);
}

TEST(RendererTest, GroundTruthDepthAndLabels) {
  const Site site = testing::MakeHall();
  const Camera camera = Camera::OpenCV(320, 240, 250, 250, 160, 120, -0.1, 0.02, 0, 0);
  MAKE_RENDERER_OR_SKIP(renderer, site, camera);
  // Facing the +x wall from 4 m away, the column out of view behind.
  const Rigid3d cam_from_world = LookAt({16, 3, 2.5}, {20, 3, 2.5});
  const GroundTruthImages truth = renderer->RenderGroundTruth(cam_from_world);
  EXPECT_NEAR(truth.depth.at<float>(120, 160), 4.0, 1e-3);
  EXPECT_EQ(truth.instance.at<int>(120, 160), 11);
  EXPECT_EQ(truth.label.at<std::uint8_t>(120, 160), static_cast<int>(Label::kWall));
  // Looking down at the floor.
  const GroundTruthImages floor = renderer->RenderGroundTruth(LookAt({5, 3, 2.0}, {5.001, 3, 0}));
  EXPECT_NEAR(floor.depth.at<float>(120, 160), 2.0, 2e-3);
  EXPECT_EQ(floor.label.at<std::uint8_t>(120, 160), static_cast<int>(Label::kGround));
  EXPECT_EQ(floor.instance.at<int>(120, 160), -1);
}

double LaplacianVariance(const cv::Mat& image) {
  cv::Mat gray, lap;
  cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
  cv::Laplacian(gray, lap, CV_64F);
  cv::Scalar mean, stddev;
  cv::meanStdDev(lap, mean, stddev);
  return stddev[0] * stddev[0];
}

// Flying sideways past the +x wall (4 m away) with a 20 ms exposure at 0.5 and at 2 m/s.
TEST(RendererTest, MotionBlurGrowsWithSpeedAndMatchesTheBlurLength) {
  const Site site = testing::MakeHall();
  const Camera camera = Camera::OpenCV(640, 480, 460, 460, 319.5, 239.5, -0.08, 0.015, 0, 0);
  RenderOptions options;
  options.noise = false;
  MAKE_RENDERER_OR_SKIP(renderer, site, camera, options);
  const double exposure = 0.02, depth = 4.0;
  auto frame = [&](double speed, double* blur_px) {
    std::vector<Rigid3d> subframes, shutter;
    for (int j = 0; j < 8; ++j) {
      const double dt = -exposure / 2 + exposure * (j + 0.5) / 8;
      subframes.push_back(LookAt({16, 6 + speed * dt, 2.5}, {20, 6 + speed * dt, 2.5}));
    }
    for (int j = 0; j <= 8; ++j) {
      const double dt = -exposure / 2 + exposure * j / 8;
      shutter.push_back(LookAt({16, 6 + speed * dt, 2.5}, {20, 6 + speed * dt, 2.5}));
    }
    const GroundTruthImages truth = renderer->RenderGroundTruth(LookAt({16, 6, 2.5}, {20, 6, 2.5}));
    *blur_px = BlurLengthPx(camera, truth.depth, shutter, 4);
    return renderer->RenderImage(subframes, 3);
  };
  double slow_blur = 0, fast_blur = 0;
  const cv::Mat slow = frame(0.5, &slow_blur), fast = frame(2.0, &fast_blur);
  const cv::Mat still = renderer->RenderImage({LookAt({16, 6, 2.5}, {20, 6, 2.5})}, 3);
  // Analytic blur at the image centre: speed * exposure * f / depth (more towards the edges
  // of a distorted lens and on nearer surfaces).
  EXPECT_NEAR(slow_blur, 0.5 * exposure * 460 / depth, 0.35 * 0.5 * exposure * 460 / depth);
  EXPECT_NEAR(fast_blur / slow_blur, 4.0, 0.2);
  const double sharp = LaplacianVariance(still), a = LaplacianVariance(slow), b = LaplacianVariance(fast);
  std::printf("laplacian variance: still %.1f, 0.5 m/s %.1f (blur %.2f px), 2 m/s %.1f (blur %.2f px)\n", sharp, a,
              slow_blur, b, fast_blur);
  EXPECT_GT(sharp, a);
  EXPECT_GT(a, 1.5 * b);
}

}  // namespace
}  // namespace mavis
