// The sensors on the site engineer's `small` preset: realism checks and the flights end to end.
#include <filesystem>

#include <gtest/gtest.h>
#include <opencv2/features2d.hpp>

#include "capture/renderer.h"
#include "capture/scripted_capture.h"
#include "capture/survey.h"
#include "datasets/capture_log.h"
#include "datasets/site_generator.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

const Site& SmallSite() {
  static const Site site = [] {
    SiteOptions options;
    options.preset = "small";
    options.seed = 1;
    options.texture_size = 512;
    return GenerateSite(options);
  }();
  return site;
}

int FirstColumn(const Site& site) {
  for (const SiteInstance& instance : site.instances) {
    if (instance.label == Label::kColumn) return instance.id;
  }
  return -1;
}

fs::path TempDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("mavis_capture_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  return dir;
}

TEST(SiteCaptureTest, SiftFindsEnoughFeaturesOnAColumnFrame) {
  const Site& site = SmallSite();
  const int column = FirstColumn(site);
  ASSERT_GE(column, 0);
  CaptureOptions capture;
  OrbitOptions orbit;
  orbit.instance = column;
  const SiteRaycaster raycaster(site.mesh);
  const Trajectory path = OrbitPath(site, raycaster, capture.MakeCamera(), orbit);
  std::unique_ptr<Renderer> renderer;
  try {
    renderer = std::make_unique<Renderer>(site, capture.MakeCamera(), capture.MakeRenderOptions());
  } catch (const RenderContextError& e) {
    GTEST_SKIP() << "no EGL/OpenGL context: " << e.what();
  }
  const double t = 0.5 * (path.start_time() + path.end_time());
  std::vector<Rigid3d> subframes;
  for (double ts : SubframeTimes(t, capture.exposure, capture.subframes)) subframes.push_back(path.Sample(ts).Inverse());
  const cv::Mat image = renderer->RenderImage(subframes, 1);
  ASSERT_EQ(image.cols, 640);
  ASSERT_EQ(image.rows, 480);
  // The column fills the middle of the frame.
  const GroundTruthImages truth = renderer->RenderGroundTruth(path.Sample(t).Inverse());
  EXPECT_EQ(truth.instance.at<int>(240, 320), column);
  std::vector<cv::KeyPoint> keypoints;
  cv::SIFT::create()->detect(image, keypoints);
  std::printf("SIFT keypoints in a 640x480 orbit frame of column %d: %zu\n", column, keypoints.size());
  EXPECT_GE(keypoints.size(), 500u);
}

TEST(SiteCaptureTest, OrbitCaptureWritesAReadableLog) {
  const Site& site = SmallSite();
  CaptureOptions capture;
  capture.fps = 2.0;
  capture.pose_noise_m = 0.05;
  capture.pose_noise_deg = 0.5;
  capture.ground_truth = true;
  OrbitOptions orbit;
  orbit.instance = FirstColumn(site);
  orbit.speed = 3.0;  // a fast single turn keeps the test short
  orbit.height_min = 1.5;
  orbit.height_max = 1.6;
  const fs::path out = TempDir("orbit");
  try {
    const CaptureSummary summary = CaptureOrbit(site, orbit, capture, out);
    EXPECT_GE(summary.frames, 5);
    EXPECT_GT(summary.lidar_frames, 10u);
  } catch (const RenderContextError& e) {
    GTEST_SKIP() << "no EGL/OpenGL context: " << e.what();
  }
  const CaptureLog log = ReadCaptureLog(out);
  ASSERT_GE(log.frames.size(), 5u);
  EXPECT_FALSE(log.imu.empty());
  EXPECT_FALSE(log.lidar.empty());
  double position_error = 0;
  for (const CaptureFrame& f : log.frames) {
    ASSERT_TRUE(f.world_from_cam_gt.has_value());
    EXPECT_TRUE(std::isfinite(f.blur_px));
    // 3 m/s, 20 ms, ~1.5 m: many pixels.
    EXPECT_GT(f.blur_px, 3.0);
    EXPECT_LT(f.blur_px, 60.0);
    EXPECT_EQ(f.instance, orbit.instance);
    position_error += (f.world_from_cam.translation - f.world_from_cam_gt->translation).squaredNorm();
  }
  EXPECT_NEAR(std::sqrt(position_error / log.frames.size()), 0.05, 0.03);
  EXPECT_TRUE(fs::exists(out / "gt" / "000000_depth.exr"));
  fs::remove_all(out);
}

TEST(SiteCaptureTest, SurveyMapsTheSite) {
  const Site& site = SmallSite();
  SurveyOptions options;
  options.points_per_second = 50000;  // a quarter of the rate keeps the test short
  const SurveyResult result = RunSurvey(site, options);
  ASSERT_GT(result.map.size(), 10000u);
  std::array<int, 5> counts{};
  for (std::uint8_t l : result.map.label) ++counts[std::min<int>(l, 4)];
  EXPECT_GT(counts[1], 1000);  // ground
  EXPECT_GT(counts[2], 1000);  // roof
  EXPECT_GT(counts[3], 1000);  // walls
  EXPECT_GT(counts[4], 200);   // columns
  // Every point stays inside the hall (up to noise and drift).
  for (const Eigen::Vector3f& p : result.map.points) {
    ASSERT_TRUE(((p.cast<double>() - site.bounds_min).array() > -0.5).all());
    ASSERT_TRUE(((p.cast<double>() - site.bounds_max).array() < 0.5).all());
  }
  EXPECT_LT(result.final_drift, 0.5);
  const fs::path out = TempDir("survey");
  WriteSurvey(out, result, options);
  EXPECT_TRUE(fs::exists(out / "map.ply"));
  fs::remove_all(out);
}

}  // namespace
}  // namespace mavis
