#include <filesystem>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "capture/renderer.h"
#include "core/error.h"
#include "core/fs.h"
#include "datasets/capture_log.h"
#include "datasets/tum.h"
#include "flight/mission/fly.h"
#include "tests/float_environment.h"
#include "tests/flight/mission_scene.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

// One column of the small site, closed loop, few 160 × 120 frames.
TEST(Fly, ScansAColumnWithoutCollisions) {
  const fs::path root = fs::temp_directory_path() / "mavis_fly_test";
  fs::remove_all(root);
  const fs::path site_dir = PlanSmallSite(root);
  FlyOptions options;
  options.instances = {101};
  options.camera_scale = 0.125;
  options.capture.fps = 0.5;
  options.capture.subframes = 1;
  options.capture.msaa = 1;
  options.capture.pose_noise_m = 0.01;
  nlohmann::json j;
  const std::set<unsigned> float_environments = test::FloatEnvironments();
  try {
    j = RunFly(options, site_dir, root / "plan", root / "log");
  } catch (const RenderContextError& e) {
    fs::remove_all(root);
    GTEST_SKIP() << "no EGL/OpenGL context: " << e.what();
  }
  // A later stage in the same process (the splat trainer) must compute as it would alone.
  EXPECT_EQ(test::FloatEnvironments(), float_environments) << "the flight changed the floating-point environment";
  EXPECT_EQ(j["collisions"], 0);
  EXPECT_GT(j["min_clearance"].get<double>(), options.body_radius);
  ASSERT_EQ(j["instances"].size(), 1u);
  EXPECT_EQ(j["instances"][0]["id"], 101);
  EXPECT_TRUE(j["instances"][0]["scanned"].get<bool>());
  // α on arrival (after the mapped transit to the entry); exploration flies only when it is < τ.
  const nlohmann::json& exploration = j["instances"][0]["exploration"];
  const double alpha_on_arrival = exploration["alpha_on_arrival"].get<double>();
  EXPECT_GT(alpha_on_arrival, 0.0);
  EXPECT_EQ(exploration["explored"].get<bool>(), alpha_on_arrival < options.exploration.tau);
  EXPECT_GE(exploration["alpha"].get<double>(), options.exploration.tau);
  // Coverage of the visible surface is at least the raw coverage.
  EXPECT_GE(j["instances"][0]["coverage_observable"].get<double>(), j["instances"][0]["coverage"].get<double>());
  EXPECT_LE(j["instances"][0]["observable"].get<double>(), 1.0);
  EXPECT_LT(j["tracker"]["flight"]["ape_rmse"].get<double>(), 0.05);
  EXPECT_EQ(j["planner"]["transit"]["failures"], 0);
  // The log reads back, every frame belongs to the scan, reference.tum pairs with poses_gt.tum.
  const CaptureLog log = ReadCaptureLog(root / "log");
  ASSERT_GE(log.frames.size(), 3u);
  EXPECT_EQ(log.camera.width, 160);
  for (const CaptureFrame& f : log.frames) {
    EXPECT_EQ(f.instance, 101);
    EXPECT_GE(f.timestamp, j["instances"][0]["scan"]["start"].get<double>());
    EXPECT_LE(f.timestamp, j["instances"][0]["scan"]["end"].get<double>());
  }
  const std::vector<TimedPose> reference = ReadTum(root / "log" / "reference.tum");
  const std::vector<TimedPose> flown = ReadTum(root / "log" / "poses_gt.tum");
  ASSERT_EQ(reference.size(), flown.size());
  for (std::size_t i = 0; i < reference.size(); ++i) {
    EXPECT_DOUBLE_EQ(reference[i].timestamp, flown[i].timestamp);
    EXPECT_LT((reference[i].pose.translation - flown[i].pose.translation).norm(), 0.1);
  }
  EXPECT_TRUE(fs::exists(root / "log" / "flight.json"));
  EXPECT_TRUE(fs::exists(root / "log" / "coverage_missed.ply"));
  EXPECT_TRUE(fs::exists(root / "log" / "coverage_hidden.ply"));
  EXPECT_FALSE(log.imu.empty());
  fs::remove_all(root);
}

TEST(Fly, RejectsBadSelections) {
  FlyOptions options;
  options.classes = {"roof"};
  EXPECT_THROW(options.Check(), InputError);
  options.classes.clear();
  options.camera_scale = 0;
  EXPECT_THROW(options.Check(), InputError);
}

}  // namespace
}  // namespace mavis
