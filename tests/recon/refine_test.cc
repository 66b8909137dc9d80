// The refine stage end to end on a small rendered capture log (synthetic column, no renderer).
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>

#include <opencv2/imgproc.hpp>
#include <spdlog/sinks/ringbuffer_sink.h>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "datasets/capture_log.h"
#include "datasets/colmap.h"
#include "datasets/tum.h"
#include "recon/refine.h"
#include "recon/synthetic.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

SyntheticSceneOptions SceneOptions() {
  SyntheticSceneOptions o;
  o.camera = Camera::OpenCV(480, 360, 360, 360, 239.5, 179.5, -0.1, 0.02, 3e-4, -2e-4);
  o.rings = 2;
  o.cameras_per_ring = 18;
  o.ring_bottom = 1.0;
  o.ring_spacing = 1.0;
  o.num_points = 0;
  o.num_floor_points = 0;
  o.seed = 3;
  return o;
}

class RefineStage : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / fmt::format("mavis_refine_test_{}", ::getpid());
    fs::create_directories(root_);
    const SyntheticSceneOptions o = SceneOptions();
    const SyntheticScene scene = MakeSyntheticScene(o);
    CaptureLogWriter writer(root_ / "log");
    for (std::size_t i = 0; i < scene.true_cam_from_world.size(); ++i) {
      CaptureFrame frame;
      frame.id = static_cast<int>(i);
      frame.timestamp = 0.1 * static_cast<double>(i);
      frame.world_from_cam = scene.reconstruction.images[i].prior_cam_from_world.Inverse();
      if (i == 10) {  // a prior far off: 1 m and 10 degrees
        frame.world_from_cam.translation += Eigen::Vector3d(0.6, -0.8, 0.0);
        frame.world_from_cam.rotation *= Eigen::Quaterniond(Eigen::AngleAxisd(0.17, Eigen::Vector3d::UnitY()));
      }
      frame.world_from_cam_gt = scene.true_cam_from_world[i].Inverse();
      // Frame 5 is blank: no features.
      cv::Mat grey = i == 5 ? cv::Mat(o.camera.height, o.camera.width, CV_8U, cv::Scalar(90))
                            : RenderSyntheticColumn(o, scene.true_cam_from_world[i]);
      cv::Mat bgr;
      cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
      writer.AddFrame(frame, bgr);
    }
    CaptureLog meta;
    meta.camera = o.camera;
    meta.source = "simulator";
    writer.Finish(meta);
    const nlohmann::json instances = {
        {"instances",
         {{{"id", 7}, {"class", "column"}, {"round", true}, {"centre", {0, 0, 0}}, {"normal", {1, 0, 0}},
           {"yaw", 0.0}, {"size", {0.8, 0.8, 3.2}}, {"bbox_min", {-0.4, -0.4, 0.0}}, {"bbox_max", {0.4, 0.4, 3.2}}}}}};
    WriteFileAtomic(root_ / "instances.json", instances.dump());
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }

  static RefineOptions Options() {
    RefineOptions o;
    o.matching.scene_depth = 2.8;
    o.features.max_features = 1000;
    o.matching.max_pairs_per_image = 8;
    return o;
  }

  static fs::path root_;
};
fs::path RefineStage::root_;

TEST_F(RefineStage, RefinesRenderedCaptureAndWritesOutputs) {
  const fs::path instances = root_ / "instances.json";
  const nlohmann::json m = RunRefine(Options(), root_ / "log", nullptr, &instances, root_ / "out");
  std::printf("%s\n", m["accuracy"].dump().c_str());
  std::printf("reprojection %s, refined %d, seconds %s\n", m["reprojection"].dump().c_str(), m["refined"].get<int>(),
              m["seconds"].dump().c_str());
  const nlohmann::json& prior = m["accuracy"]["prior"];
  const nlohmann::json& refined = m["accuracy"]["refined"];
  // 36 frames leave the gauge (fixed by the priors alone) uncertain to about a centimetre and a
  // few tenths of a degree; the 1 cm / 0.1° figures need a flight's worth of frames
  // (bundle_adjustment_test, benchmarks/recon).
  EXPECT_LT(refined["median_m"].get<double>(), 0.4 * prior["median_m"].get<double>());
  EXPECT_LT(refined["median_deg"].get<double>(), 0.4 * prior["median_deg"].get<double>());
  EXPECT_LT(m["reprojection"]["mean_px"].get<double>(), 0.5);
  // The blank frame and the far-off one are reported and left at their priors; the rest refine.
  const std::vector<TimedPose> poses = ReadTum(root_ / "out" / "poses.tum");
  const std::vector<TimedPose> priors = ReadTum(root_ / "log" / "poses.tum");
  const std::vector<TimedPose> truth = ReadTum(root_ / "log" / "poses_gt.tum");
  std::printf("frame 10: refined %.3f m / %.2f deg from truth, prior %.3f m / %.2f deg\n",
              (poses[10].pose.translation - truth[10].pose.translation).norm(),
              RotationAngleDeg(poses[10].pose.rotation, truth[10].pose.rotation),
              (priors[10].pose.translation - truth[10].pose.translation).norm(),
              RotationAngleDeg(priors[10].pose.rotation, truth[10].pose.rotation));
  std::printf("unrefined %s\n", m["unrefined"].dump().c_str());
  ASSERT_EQ(m["unrefined"].size(), 2u) << m["unrefined"].dump();
  EXPECT_EQ(m["unrefined"][0]["frame"], 5);
  EXPECT_EQ(m["unrefined"][0]["reason"], "no features");
  EXPECT_EQ(m["unrefined"][1]["frame"], 10);
  EXPECT_EQ(m["refined"], 34);
  // The corrections (what a user without ground truth judges a refinement by): every refined
  // frame counted once, about as far as its prior was off (priors 5 cm / 1 deg RMS here).
  const nlohmann::json& c = m["corrections"];
  EXPECT_EQ(c["frames"], 34);
  int counted = 0;
  for (int n : c["histogram_m"]["counts"]) counted += n;
  EXPECT_EQ(counted, 34);
  EXPECT_GT(c["median_m"].get<double>(), 0.5 * prior["median_m"].get<double>());
  EXPECT_LT(c["median_m"].get<double>(), 2.0 * prior["median_m"].get<double>());

  EXPECT_NE(m["unrefined"][1]["reason"].get<std::string>().find("a prior far off"), std::string::npos)
      << m["unrefined"][1]["reason"];
  const std::string csv = ReadTextFile(root_ / "out" / "unrefined.csv");
  EXPECT_EQ(csv.rfind("frame,reason\n5,no features\n10,", 0), 0u) << csv;

  ASSERT_EQ(poses.size(), 36u);
  EXPECT_LT((poses[10].pose.translation - priors[10].pose.translation).norm(), 1e-9);
  // No frame moved from its prior by more than the tolerance (4 sigmas: 0.2 m, 4 degrees), so
  // none ends further from the truth than its prior plus that.
  for (std::size_t i = 0; i < poses.size(); ++i) {
    EXPECT_LE((poses[i].pose.translation - priors[i].pose.translation).norm(), 0.2) << i;
    EXPECT_LE(RotationAngleDeg(poses[i].pose.rotation, priors[i].pose.rotation), 4.0) << i;
  }
  const ColmapModel model = ReadColmapText(root_ / "out" / "sparse");
  EXPECT_EQ(model.images.size(), 36u);
  EXPECT_GT(model.points.size(), 100u);
  const nlohmann::json views = nlohmann::json::parse(ReadTextFile(root_ / "out" / "views" / "7.json"));
  EXPECT_GT(views["train"].size(), 20u);
  EXPECT_GE(views["test"].size(), 3u);
  EXPECT_TRUE(fs::is_regular_file(root_ / "out" / "points" / "7.ply"));
}

TEST_F(RefineStage, KeepListFailureCases) {
  // Everything dropped by triage: a clear input error and no output folder.
  WriteFileAtomic(root_ / "none.txt", "# nothing kept\n");
  const fs::path none = root_ / "none.txt";
  try {
    RunRefine(Options(), root_ / "log", &none, nullptr, root_ / "out_none");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("all 36 frames"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(root_ / "out_none"));

  // Two frames only: a warning, then refined from their priors or left there with a reason,
  // never moved beyond the tolerance.
  WriteFileAtomic(root_ / "two.txt", "0\n1\n");
  const fs::path two = root_ / "two.txt";
  const auto sink = std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(64);
  spdlog::default_logger()->sinks().push_back(sink);
  const nlohmann::json m = RunRefine(Options(), root_ / "log", &two, nullptr, root_ / "out_two");
  spdlog::default_logger()->sinks().pop_back();
  bool warned = false;
  for (const std::string& line : sink->last_formatted()) warned |= line.find("only two frames") != std::string::npos;
  EXPECT_TRUE(warned);
  EXPECT_EQ(m["kept_by_triage"], 2);
  EXPECT_EQ(m["dropped_by_triage"].size(), 34u);
  EXPECT_EQ(m["refined"].get<int>() + static_cast<int>(m["unrefined"].size()), 2);
  const std::vector<TimedPose> poses = ReadTum(root_ / "out_two" / "poses.tum");
  const std::vector<TimedPose> priors = ReadTum(root_ / "log" / "poses.tum");
  ASSERT_EQ(poses.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_LE((poses[i].pose.translation - priors[i].pose.translation).norm(), 0.2) << i;
    EXPECT_LE(RotationAngleDeg(poses[i].pose.rotation, priors[i].pose.rotation), 4.0) << i;
  }
}

}  // namespace
}  // namespace mavis
