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

const Site& PaperSite() {
  static const Site site = [] {
    SiteOptions options;
    options.preset = "paper";
    options.seed = 1;
    options.texture_size = 64;  // geometry only
    return GenerateSite(options);
  }();
  return site;
}

// The `paper` survey reaches every leg end (the legs cover the whole hall).
TEST(SiteCaptureTest, PaperSurveyPathReachesEveryLeg) {
  const Site& site = PaperSite();
  const SiteRaycaster raycaster(site.mesh);
  std::vector<Eigen::Vector3d> skipped;
  const SurveyPathOptions options;
  const std::vector<Eigen::Vector3d> waypoints = SurveyWaypoints(site, raycaster, options, &skipped);
  for (const Eigen::Vector3d& p : skipped) ADD_FAILURE() << "leg end skipped at " << p.transpose();
  // Every leg is flown: waypoints on its line at least 60 m apart (the hall is 80 m long; the
  // closed plant room takes 15 m off the northern legs).
  const double across = site.bounds_max.y() - site.bounds_min.y() - 2 * options.margin;
  const int legs = int(std::round(across / options.leg_spacing)) + 1;
  for (int k = 0; k < legs; ++k) {
    const double y = site.bounds_min.y() + options.margin + across * k / (legs - 1);
    double x0 = 1e9, x1 = -1e9;
    for (const Eigen::Vector3d& w : waypoints) {
      if (std::abs(w.y() - y) < 1.0) x0 = std::min(x0, w.x()), x1 = std::max(x1, w.x());
    }
    EXPECT_GT(x1 - x0, 60.0) << "leg at y = " << y;
  }
  // The path spans the hall along both axes to within a few metres of the walls.
  Eigen::Vector2d lo(1e9, 1e9), hi(-1e9, -1e9);
  for (const Eigen::Vector3d& w : waypoints) lo = lo.cwiseMin(w.head<2>()), hi = hi.cwiseMax(w.head<2>());
  EXPECT_LT((lo - site.bounds_min.head<2>()).maxCoeff(), 3.0);
  EXPECT_LT((site.bounds_max.head<2>() - hi).maxCoeff(), 3.0);
}

// The pilaster of `paper` (a column against the east wall) is orbited over its free side.
TEST(SiteCaptureTest, PaperPilasterOrbitSweepsTheFreeSide) {
  const Site& site = PaperSite();
  const SiteInstance* pilaster = nullptr;
  for (const SiteInstance& instance : site.instances) {
    if (instance.label == Label::kColumn && instance.bbox_max.x() > site.bounds_max.x() - 0.05) pilaster = &instance;
  }
  ASSERT_NE(pilaster, nullptr);
  const SiteRaycaster raycaster(site.mesh);
  OrbitOptions orbit;
  orbit.instance = pilaster->id;
  const CaptureOptions capture;
  const Trajectory path = OrbitPath(site, raycaster, capture.MakeCamera(), orbit);
  const Eigen::Vector2d axis = 0.5 * (pilaster->bbox_min + pilaster->bbox_max).head<2>();
  double min_angle = 10, max_angle = -10;
  for (const Rigid3d& pose : path.poses()) {
    EXPECT_LT(pose.translation.x(), site.bounds_max.x() - orbit.min_clearance);
    EXPECT_GE(raycaster.Clearance(pose.translation, 1.0), orbit.min_clearance);
    // Angles about the axis, measured from the wall's inward normal (-x).
    const double a = std::atan2(pose.translation.y() - axis.y(), axis.x() - pose.translation.x());
    min_angle = std::min(min_angle, a), max_angle = std::max(max_angle, a);
  }
  // Nearly the whole free half (the roof beam over the pilaster lowers the band instead of
  // splitting the arc).
  EXPECT_GT(max_angle - min_angle, 150 * M_PI / 180);
}

}  // namespace
}  // namespace mavis
