// The `small` site flown closed loop on the estimate (FlyOptions::estimator "eskf"): the
// issue's bars on one column, then the same flight with 2 s of LiDAR dropout in its scan (held,
// or landed), and with the IMU's biases at their worst case.
#include <cmath>
#include <filesystem>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "capture/renderer.h"
#include "core/fs.h"
#include "datasets/capture_log.h"
#include "datasets/tum.h"
#include "flight/mission/fly.h"
#include "tests/flight/mission_scene.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

FlyOptions OnTheEstimate() {
  FlyOptions options;
  options.estimator = "eskf";
  options.instances = {101};
  options.camera_scale = 0.125;
  options.capture.fps = 0.5;
  options.capture.subframes = 1;
  options.capture.msaa = 1;
  return options;
}

class FlyOnEstimate : public ::testing::Test {
 protected:
  // The plan, and the clean flight on the estimate every test compares with or starts from.
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / "mavis_fly_estimate_test";
    fs::remove_all(root_);
    site_ = PlanSmallSite(root_);
    have_context_ = Fly(OnTheEstimate(), "log", &clean_);
  }
  void SetUp() override {
    if (!have_context_) GTEST_SKIP() << "no EGL/OpenGL context";
  }
  // The middle of the clean flight's scan, where the dropout tests cut the LiDAR for 2 s.
  static FlyOptions WithDropout() {
    const nlohmann::json& scan = clean_["instances"][0]["scan"];
    FlyOptions options = OnTheEstimate();
    options.lidar_dropout_start = 0.5 * (scan["start"].get<double>() + scan["end"].get<double>());
    options.lidar_dropout_seconds = 2.0;
    return options;
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }
  // Flies `options` into root/name; false when there is no OpenGL context.
  static bool Fly(const FlyOptions& options, const std::string& name, nlohmann::json* j) {
    try {
      *j = RunFly(options, site_, root_ / "plan", root_ / name);
    } catch (const RenderContextError&) {
      return false;
    }
    return true;
  }
  static fs::path root_, site_;
  static bool have_context_;
  static nlohmann::json clean_;
};
fs::path FlyOnEstimate::root_, FlyOnEstimate::site_;
bool FlyOnEstimate::have_context_ = false;
nlohmann::json FlyOnEstimate::clean_;

TEST_F(FlyOnEstimate, MeetsTheBarsOnAColumn) {
  const nlohmann::json& j = clean_;
  EXPECT_EQ(j["collisions"], 0);
  EXPECT_GT(j["min_clearance"].get<double>(), 0.2);
  EXPECT_TRUE(j["fault"].is_null()) << j["fault"].dump();
  ASSERT_TRUE(j["instances"][0]["scanned"].get<bool>());
  const nlohmann::json& e = j["estimator"];
  std::printf("estimate vs truth: body APE %.4f m, %.3f deg; frames %.4f m; tracking APE %.4f m\n",
              e["body"]["ape_rmse"].get<double>(), e["body"]["ape_rot_rmse_deg"].get<double>(),
              e["frames"]["ape_rmse"].get<double>(), j["tracker"]["flight"]["ape_rmse"].get<double>());
  EXPECT_LE(e["body"]["ape_rmse"].get<double>(), 0.03);
  EXPECT_LE(e["body"]["ape_rot_rmse_deg"].get<double>(), 0.3);
  EXPECT_LE(e["frames"]["ape_rmse"].get<double>(), 0.03);
  EXPECT_LE(j["tracker"]["flight"]["ape_rmse"].get<double>(), 0.05);
  EXPECT_EQ(e["updated"], e["scans"]);  // every scan matched the map
  // The log: poses.tum is the estimate (close to, but not, the truth), a covariance row per frame.
  const CaptureLog log = ReadCaptureLog(root_ / "log");
  ASSERT_GE(log.frames.size(), 3u);
  double max_error = 0, sum = 0;
  for (const CaptureFrame& f : log.frames) {
    ASSERT_TRUE(f.world_from_cam_gt.has_value());
    const double error = (f.world_from_cam.translation - f.world_from_cam_gt->translation).norm();
    max_error = std::max(max_error, error);
    sum += error;
  }
  EXPECT_GT(sum, 0.0);
  EXPECT_LT(max_error, 0.05);
  const std::string csv = ReadTextFile(root_ / "log" / "covariance.csv");
  EXPECT_EQ(static_cast<std::size_t>(std::count(csv.begin(), csv.end(), '\n')), log.frames.size() + 1);
}

// 2 s without LiDAR returns in the middle of the scan: past fault_unmatched_seconds (1.5 s) the
// estimator faults and the mission holds instead of flying on, never touching anything; or, had
// it flown on, within the same bounds.
TEST_F(FlyOnEstimate, StopsSafelyOnALidarDropout) {
  const FlyOptions options = WithDropout();
  nlohmann::json j;
  ASSERT_TRUE(Fly(options, "dropout", &j));
  EXPECT_EQ(j["collisions"], 0);
  EXPECT_GT(j["min_clearance"].get<double>(), 0.2);
  if (j["fault"].is_null()) {
    EXPECT_LE(j["estimator"]["body"]["ape_rmse"].get<double>(), 0.03);
    EXPECT_LE(j["tracker"]["flight"]["ape_rmse"].get<double>(), 0.05);
  } else {
    std::printf("fault: %s\n", j["fault"].dump().c_str());
    EXPECT_NE(j["fault"]["reason"].get<std::string>().find("too few correspondences"), std::string::npos);
    EXPECT_EQ(j["fault"]["action"], "hold");
    const double t = j["fault"]["time"].get<double>();
    EXPECT_GE(t, options.lidar_dropout_start + 1.5);
    EXPECT_LE(t, options.lidar_dropout_start + 2.0);
    // The mission stopped: the scan was cut short, the flight ended after the hold.
    EXPECT_TRUE(j["instances"][0]["scan"].contains("interrupted_after_legs"));
    EXPECT_LE(j["duration"].get<double>(), t + options.fault_hold_seconds + 0.1);
  }
}

// The same dropout answered by landing: down from where the fault left it to just above the
// floor's inflation, without a contact.
TEST_F(FlyOnEstimate, LandsOnALidarDropout) {
  FlyOptions options = WithDropout();
  options.fault_action = "land";
  nlohmann::json j;
  ASSERT_TRUE(Fly(options, "land", &j));
  ASSERT_FALSE(j["fault"].is_null());
  EXPECT_EQ(j["fault"]["action"], "land");
  EXPECT_EQ(j["collisions"], 0);
  EXPECT_GT(j["min_clearance"].get<double>(), 0.2);
  const double from = j["fault"]["position"][2].get<double>(), to = j["fault"]["landed_at"][2].get<double>();
  EXPECT_LT(to, from - 0.5);  // the column's scan flies at ≥ 0.8 m over a floor at 0
  EXPECT_LT(to, 0.6);
  const std::vector<TimedPose> body = ReadTum(root_ / "land" / "body_gt.tum");
  ASSERT_FALSE(body.empty());
  EXPECT_NEAR(body.back().pose.translation.z(), to, 0.1);  // it came down there
}

// Turn-on biases at the BMI088 data sheet's worst case (zero-g offset ±20 mg, zero-rate offset
// ±1 °/s) as the per-axis σ, the filter's P₀ set to the same data sheet figures: it flies within
// the bars, or stops safely saying why.
TEST_F(FlyOnEstimate, CopesWithWorstCaseImuBiases) {
  FlyOptions options = OnTheEstimate();
  options.imu.accel_initial_bias = 0.020 * 9.80665;
  options.imu.gyro_initial_bias = 1.0 * M_PI / 180.0;
  options.localization.init_sigma_accel_bias = options.imu.accel_initial_bias;
  options.localization.init_sigma_gyro_bias = options.imu.gyro_initial_bias;
  nlohmann::json j;
  ASSERT_TRUE(Fly(options, "biased", &j));
  EXPECT_EQ(j["collisions"], 0);
  EXPECT_GT(j["min_clearance"].get<double>(), 0.2);
  std::printf("worst-case biases: body APE %.4f m, %.3f deg; tracking APE %.4f m; fault %s\n",
              j["estimator"]["body"]["ape_rmse"].get<double>(), j["estimator"]["body"]["ape_rot_rmse_deg"].get<double>(),
              j["tracker"]["flight"]["ape_rmse"].get<double>(), j["fault"].dump().c_str());
  if (j["fault"].is_null()) {
    EXPECT_LE(j["estimator"]["body"]["ape_rmse"].get<double>(), 0.03);
    EXPECT_LE(j["estimator"]["body"]["ape_rot_rmse_deg"].get<double>(), 0.3);
    EXPECT_LE(j["tracker"]["flight"]["ape_rmse"].get<double>(), 0.05);
  } else {
    EXPECT_FALSE(j["fault"]["reason"].get<std::string>().empty());
  }
}

}  // namespace
}  // namespace mavis
