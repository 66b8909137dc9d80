#include "splatting/trainer.h"

#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"
#include "tests/splatting/test_scene.h"

namespace mavis {
namespace {

using testing::RandomGaussians;
using testing::SyntheticData;

std::filesystem::path TempDir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / "mavis_splatting_test" / name;
  std::filesystem::remove_all(dir);
  return dir;
}

Gaussians Truth() {
  Gaussians m = RandomGaussians<float>(150, 21, 0.7, 0.12, 0.0);
  for (float& o : m.opacities) o = 2.0f;
  return m;
}

SplatOptions SmallRun(int iterations) {
  SplatOptions o;
  o.iterations = iterations;
  o.random_init = 800;
  o.densify_from = 50;
  o.densify_every = 50;
  o.opacity_reset_every = 0;
  o.sh_degree_every = 100;
  o.checkpoint_every = 0;
  o.write_renders = false;
  // At 64 x 48 the mean-over-pixels loss has ~100x the per-pixel gradient of a 640 x 480 run,
  // so the reference threshold densifies far more; the cap keeps the tests small.
  o.max_gaussians = 1500;
  return o;
}

TEST(TrainSplat, PsnrRisesOnASyntheticScene) {
  const TrainingData data = SyntheticData(Truth(), 24, 64, 48);
  SplatOptions o = SmallRun(1);
  const double before = TrainSplat(o, data, TempDir("before"))["psnr"];
  o.iterations = 400;
  const auto dir = TempDir("train");
  const nlohmann::json m = TrainSplat(o, data, dir);
  EXPECT_EQ(m["test_views"], 3);
  EXPECT_EQ(m["iterations"], 400);
  EXPECT_GT(double(m["psnr"]), before + 6) << m.dump(2);
  EXPECT_GT(double(m["psnr"]), 22.0) << m.dump(2);
  EXPECT_GT(double(m["ssim"]), 0.7);
  EXPECT_TRUE(std::filesystem::exists(dir / "model.ply"));
  EXPECT_TRUE(std::filesystem::exists(dir / "metrics.json"));
}

TEST(TrainSplat, NoOpacityResetAtTheEnd) {
  // A reset due on the last iteration would ship a nearly transparent model.
  const TrainingData data = SyntheticData(Truth(), 24, 64, 48);
  SplatOptions o = SmallRun(100);
  const double plain = TrainSplat(o, data, TempDir("no_reset"))["psnr"];
  o.opacity_reset_every = 100;
  const double due = TrainSplat(o, data, TempDir("reset_due"))["psnr"];
  EXPECT_NEAR(due, plain, 1e-9);
}

std::string FileBytes(const std::filesystem::path& path) { return ReadTextFile(path); }

TEST(TrainSplat, NoDensificationInTheLastInterval) {
  // Densification due on the last iteration (or within densify_every of it) would ship
  // Gaussians that were never trained: the model must equal a run that stops densifying before.
  const TrainingData data = SyntheticData(Truth(), 24, 64, 48);
  SplatOptions o = SmallRun(150);  // densification due at 100 and at 150, the last iteration
  o.max_gaussians = 0;
  const auto due = TempDir("densify_due"), stopped = TempDir("densify_stopped");
  const nlohmann::json m = TrainSplat(o, data, due);
  o.densify_until = 149;
  const nlohmann::json plain = TrainSplat(o, data, stopped);
  EXPECT_EQ(m["gaussians"], plain["gaussians"]);
  EXPECT_TRUE(FileBytes(due / "model.ply") == FileBytes(stopped / "model.ply"));
  // Nor within an interval of the end: in a 130-iteration run the one due at 100 would leave
  // its new Gaussians 30 steps, so the run equals one that stops densifying at 99.
  o.iterations = 130, o.densify_until = 15000;
  const auto late = TempDir("densify_late"), early = TempDir("densify_early");
  TrainSplat(o, data, late);
  o.densify_until = 99;
  TrainSplat(o, data, early);
  EXPECT_TRUE(FileBytes(late / "model.ply") == FileBytes(early / "model.ply"));
}

TEST(TrainSplat, ResumeEqualsAnUninterruptedRun) {
  const TrainingData data = SyntheticData(Truth(), 10, 48, 32);
  SplatOptions o = SmallRun(100);
  o.densify_every = 20, o.densify_from = 20, o.opacity_reset_every = 40, o.max_gaussians = 1000;
  // Progressive resolution (default on) changes level at 25 and 50; higher SH every 3rd step.
  o.sh_degree_every = 20, o.sh_rest_every = 3;
  o.curve_every = 10, o.curve_test_every = 20;
  const auto full = TempDir("full"), parts = TempDir("parts");
  TrainSplat(o, data, full);
  o.halt_after = 50;
  const nlohmann::json first = TrainSplat(o, data, parts);
  EXPECT_EQ(first["iterations"], 50);
  EXPECT_FALSE(first["complete"]);
  o.halt_after = 0, o.resume = true;
  const nlohmann::json second = TrainSplat(o, data, parts);
  EXPECT_EQ(second["iterations"], 100);
  EXPECT_EQ(FileBytes(full / "model.ply"), FileBytes(parts / "model.ply"));
  EXPECT_EQ(FileBytes(full / "checkpoint.bin"), FileBytes(parts / "checkpoint.bin"));
  EXPECT_EQ(FileBytes(full / "curve.csv"), FileBytes(parts / "curve.csv"));
}

TEST(TrainSplat, TrainingCurveHasARowPerWindowAndTheHeldOutFigures) {
  const TrainingData data = SyntheticData(Truth(), 24, 64, 48);
  SplatOptions o = SmallRun(100);
  o.curve_every = 10, o.curve_test_every = 50;
  const auto dir = TempDir("curve");
  const nlohmann::json m = TrainSplat(o, data, dir);
  std::istringstream csv(FileBytes(dir / "curve.csv"));
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line, "iteration,loss,psnr,gaussians,test_psnr,test_psnr_masked");
  std::vector<std::vector<std::string>> rows;
  while (std::getline(csv, line)) {
    std::vector<std::string> f;
    std::istringstream fields(line + ",");  // the trailing empty field counts
    for (std::string field; std::getline(fields, field, ',');) f.push_back(field);
    rows.push_back(f);
  }
  ASSERT_EQ(rows.size(), 10u);
  for (std::size_t i = 0; i < rows.size(); ++i) {
    ASSERT_EQ(rows[i].size(), 6u) << i;
    EXPECT_EQ(std::stoi(rows[i][0]), 10 * int(i + 1));
    EXPECT_EQ(rows[i][4].empty(), i != 4 && i != 9) << "held-out PSNR at 50 and at the end only, row " << i;
  }
  EXPECT_LT(std::stod(rows[9][1]), std::stod(rows[0][1]));  // the loss falls
  EXPECT_EQ(rows[9][4], fmt::format("{:.6f}", m["psnr"].get<double>()));  // the last row is the final evaluation
  EXPECT_EQ(std::stoul(rows[9][3]), m["gaussians"].get<std::size_t>());
  o.curve_every = 0;
  TrainSplat(o, data, TempDir("no_curve"));
  EXPECT_FALSE(std::filesystem::exists(TempDir("no_curve") / "curve.csv"));
}

TEST(ErrorMap, BlackWhereRenderAndTruthAgreeBrightWhereTheyDiffer) {
  const int w = 4, h = 2;
  std::vector<float> truth(3 * w * h, 0.5f), render = truth;
  for (int c = 0; c < 3; ++c) render[c * w * h + 1] = 0.8f;  // pixel (1, 0) off by 0.3 in every channel
  const cv::Mat map = ErrorMapToBgr8(render, truth, w, h);
  ASSERT_EQ(map.type(), CV_8UC3);
  const cv::Vec3b agree = map.at<cv::Vec3b>(0, 0), differ = map.at<cv::Vec3b>(0, 1);
  EXPECT_LT(agree[0] + agree[1] + agree[2], 30);
  EXPECT_GT(differ[0] + differ[1] + differ[2], 400);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (x != 1 || y != 0) {
        EXPECT_EQ(map.at<cv::Vec3b>(y, x), agree);
      }
}

TEST(TrainSplat, BatchedOptimiserStepsTrainAndResumeExactly) {
  const TrainingData data = SyntheticData(Truth(), 24, 64, 48);
  SplatOptions o = SmallRun(400);
  o.batch_views = 2;  // half the Adam steps, each on the mean gradient of two views
  const auto dir = TempDir("batched");
  const nlohmann::json m = TrainSplat(o, data, dir);
  EXPECT_GT(double(m["psnr"]), 20.0) << m.dump(2);
  const auto parts = TempDir("batched_parts");
  o.halt_after = 200;
  TrainSplat(o, data, parts);
  o.halt_after = 0, o.resume = true;
  TrainSplat(o, data, parts);
  EXPECT_EQ(FileBytes(dir / "model.ply"), FileBytes(parts / "model.ply"));
  o.resume = false, o.densify_every = 30;  // densification would fall inside a batch of four
  o.batch_views = 4;
  EXPECT_THROW(o.Check(), InputError);
}

TEST(TrainSplat, DensificationGrowsAnUnderfittedModelAndRespectsTheCap) {
  const TrainingData truth_views = SyntheticData(RandomGaussians<float>(400, 5, 0.8, 0.04, 0.0), 12, 64, 48);
  TrainingData data = truth_views;
  for (int i = 0; i < 10; ++i) data.points.push_back(Eigen::Vector3f(0.1f * i - 0.5f, 0.05f * i, 0.0f));
  SplatOptions o = SmallRun(300);
  o.max_gaussians = 0;
  const nlohmann::json grown = TrainSplat(o, data, TempDir("grow"));
  EXPECT_GT(int(grown["gaussians"]), 40) << grown.dump(2);
  o.max_gaussians = 25;
  const nlohmann::json capped = TrainSplat(o, data, TempDir("cap"));
  EXPECT_LE(int(capped["gaussians"]), 25);
  EXPECT_GT(int(capped["gaussians"]), 10);
}

// Views of `data` with their poses moved by ~`metres` and ~`degrees` (seeded).
std::vector<Rigid3d> PerturbPoses(TrainingData* data, double metres, double degrees, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0, 1);
  std::vector<Rigid3d> truth;
  for (auto& v : data->views) {
    truth.push_back(v.camera.cam_from_world);
    const double xi[6] = {metres * n(rng), metres * n(rng), metres * n(rng), degrees * M_PI / 180 * n(rng),
                          degrees * M_PI / 180 * n(rng), degrees * M_PI / 180 * n(rng)};
    v.camera.cam_from_world = PoseExp(xi) * v.camera.cam_from_world;
  }
  return truth;
}

double PoseError(const Rigid3d& a, const Rigid3d& b) { return (a.Inverse().translation - b.Inverse().translation).norm(); }

TEST(AlignTestPoses, RecoversPerturbedPosesWithTheModelFrozen) {
  const Gaussians truth = Truth();
  TrainingData data = SyntheticData(truth, 4, 96, 72);
  const std::vector<Rigid3d> exact = PerturbPoses(&data, 0.02, 0.5, 3);
  std::vector<const TrainingView*> views;
  for (const auto& v : data.views) views.push_back(&v);
  SplatOptions o;
  o.align_steps = 100, o.align_downscale = 1;
  const std::vector<Rigid3d> aligned = AlignTestPoses(truth, views, o, 3.0);
  std::vector<Rigid3d> given;
  for (const auto& v : data.views) given.push_back(v.camera.cam_from_world);
  const nlohmann::json before = EvaluateSplat(truth, views, 3, o.background, {}, &given);
  const nlohmann::json after = EvaluateSplat(truth, views, 3, o.background, {}, &aligned);
  for (std::size_t i = 0; i < views.size(); ++i) {
    // A small object far away: sideways shift and turn nearly trade off, so the centre error
    // shrinks less than the image error (PSNR below).
    EXPECT_LT(PoseError(aligned[i], exact[i]), 0.5 * PoseError(given[i], exact[i])) << i;
  }
  EXPECT_GT(double(after["psnr"]), double(before["psnr"]) + 15) << before["psnr"] << " -> " << after["psnr"];
  // Exact poses stay (nearly) put.
  const TrainingData posed = SyntheticData(truth, 4, 96, 72);
  std::vector<const TrainingView*> exact_views;
  for (const auto& v : posed.views) exact_views.push_back(&v);
  const std::vector<Rigid3d> still = AlignTestPoses(truth, exact_views, o, 3.0);
  for (std::size_t i = 0; i < views.size(); ++i) EXPECT_LT(PoseError(still[i], posed.views[i].camera.cam_from_world), 2e-3);
}

TEST(TrainSplat, PoseOptimisationCorrectsNoisyTrainingPoses) {
  const Gaussians truth = Truth();
  TrainingData data = SyntheticData(truth, 24, 64, 48);
  const TrainingData exact = data;
  PerturbPoses(&data, 0.03, 1.0, 5);
  for (int i = 0; i < 24; i += 8) data.views[i].camera = exact.views[i].camera;  // held-out views keep exact poses
  SplatOptions o = SmallRun(400);
  const double fixed = TrainSplat(o, data, TempDir("noisy"))["psnr"];
  o.optimize_poses = true, o.pose_from = 50, o.lr_pose_translation = 3e-3, o.lr_pose_rotation = 3e-3;
  const auto dir = TempDir("pose_opt");
  const nlohmann::json m = TrainSplat(o, data, dir);
  // The gain: +1.07 dB in the Release build (25.64 -> 26.71), +0.61 dB in the ASan build at -O1
  // (26.19 -> 26.80: the short run ends elsewhere with other rounding), so the floor is 0.5 dB.
  EXPECT_GT(double(m["psnr"]), fixed + 0.5) << fixed << " -> " << m["psnr"];
  RecordProperty("psnr_fixed_to_optimised", std::to_string(fixed) + " -> " + m["psnr"].dump());
  EXPECT_GT(double(m["pose_correction"]["mean_translation_m"]), 0.0);
  // Resume stays exact with the pose corrections in the checkpoint.
  const auto parts = TempDir("pose_opt_parts");
  o.halt_after = 170;
  TrainSplat(o, data, parts);
  o.halt_after = 0, o.resume = true;
  TrainSplat(o, data, parts);
  EXPECT_EQ(FileBytes(dir / "model.ply"), FileBytes(parts / "model.ply"));
  EXPECT_EQ(FileBytes(dir / "checkpoint.bin"), FileBytes(parts / "checkpoint.bin"));
}

TEST(TrainSplat, ProgressiveResolutionSchedule) {
  SplatOptions o;
  o.iterations = 1000, o.resolution_levels = 2, o.resolution_until = 0.5;
  EXPECT_EQ(ResolutionFactor(o, 1, 640, 480), 4);
  EXPECT_EQ(ResolutionFactor(o, 250, 640, 480), 4);
  EXPECT_EQ(ResolutionFactor(o, 251, 640, 480), 2);
  EXPECT_EQ(ResolutionFactor(o, 500, 640, 480), 2);
  EXPECT_EQ(ResolutionFactor(o, 501, 640, 480), 1);
  EXPECT_EQ(ResolutionFactor(o, 1, 64, 48), 2);  // never below 16 pixels a side
  o.resolution_levels = 0;
  EXPECT_EQ(ResolutionFactor(o, 1, 640, 480), 1);
  // Box average and intrinsics about pixel centres: a pixel-centre ray keeps its pixel.
  RasterCamera cam = testing::TestCamera(8, 6, 10);
  const RasterCamera half = DownscaleCamera(cam, 2);
  EXPECT_EQ(half.width, 4);
  EXPECT_DOUBLE_EQ((0.5 - cam.cx) / cam.fx, ((0.5 + 0.5) / 2 - 0.5 - half.cx) / half.fx);  // pixels 0 and 1 -> 0
  std::vector<float> image(3 * 8 * 6), small;
  for (std::size_t i = 0; i < image.size(); ++i) image[i] = float(i % 8);
  DownscaleImage(image, 8, 6, 2, &small);
  ASSERT_EQ(small.size(), 3u * 4 * 3);
  EXPECT_FLOAT_EQ(small[0], 0.5f);
  EXPECT_FLOAT_EQ(small[3], 6.5f);
}

TEST(HeldOutViews, NamesWinOverTheSplitAndUnknownNamesAreNamed) {
  TrainingData data = SyntheticData(Truth(), 10, 16, 16);
  SplatOptions o;
  EXPECT_EQ(HeldOutViews(o, data), (std::vector<int>{0, 8}));  // every 8th
  data.test = {3};
  EXPECT_EQ(HeldOutViews(o, data), (std::vector<int>{3}));  // a view set's split wins over test_every
  // Named views win over both, in view order, a repeated name once; the batch config sets them as JSON.
  o = nlohmann::json{{"test_views", {"view7", "view2", "view7"}}}.get<SplatOptions>();
  EXPECT_EQ(HeldOutViews(o, data), (std::vector<int>{2, 7}));
  o.test_views = {"view1", "nosuch", "view99"};
  try {
    HeldOutViews(o, data);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("2 views not in the data: nosuch, view99"), std::string::npos) << e.what();
  }
  o.test_views = {""};
  EXPECT_THROW(o.Check(), InputError);
  // The end of a run must train at full size: resolution_until 1 never would.
  o = SplatOptions{};
  o.resolution_until = 1.0;
  EXPECT_THROW(o.Check(), InputError);
  o.resolution_levels = 0;
  EXPECT_NO_THROW(o.Check());
}

// Found by tests/fuzz (splat_checkpoint): a count of 2^62 + 1 floats passed the size check
// (n * 4 wrapped to 4) and resize() threw std::length_error, an internal error.
TEST(TrainSplat, ResumeRefusesACheckpointWithAWrappingCount) {
  const TrainingData data = SyntheticData(Truth(), 4, 32, 24);
  const auto dir = TempDir("bad_checkpoint");
  std::filesystem::create_directories(dir);
  std::string bytes("MVSPLCK\n", 8);
  const std::uint32_t version = 2;
  const std::int32_t iteration = 3;
  const std::int64_t step = 3;
  const std::uint64_t count = (std::uint64_t(1) << 62) + 1;
  bytes.append(reinterpret_cast<const char*>(&version), 4);
  bytes.append(reinterpret_cast<const char*>(&iteration), 4);
  bytes.append(reinterpret_cast<const char*>(&step), 8);
  bytes.append(reinterpret_cast<const char*>(&count), 8);
  bytes.append(16, '\0');
  WriteFileAtomic(dir / "checkpoint.bin", bytes);
  SplatOptions o = SmallRun(5);
  o.resume = true;
  try {
    TrainSplat(o, data, dir);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("truncated checkpoint"), std::string::npos) << e.what();
  }
}

// A checkpoint whose view queue does not fit the data (resumed on other data) would have indexed
// past the views; one with bytes after its last field is not one this code wrote.
TEST(TrainSplat, ResumeRefusesACheckpointThatDoesNotFit) {
  const TrainingData data = SyntheticData(Truth(), 10, 32, 24);
  const auto dir = TempDir("misfit_checkpoint");
  SplatOptions o = SmallRun(40);
  o.halt_after = 3;
  TrainSplat(o, data, dir);
  const std::string good = FileBytes(dir / "checkpoint.bin");
  o.halt_after = 0, o.resume = true;
  try {
    TrainSplat(o, SyntheticData(Truth(), 3, 32, 24), dir);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("view queue names view"), std::string::npos) << e.what();
  }
  WriteFileAtomic(dir / "checkpoint.bin", good + "x");
  try {
    TrainSplat(o, data, dir);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("bytes after its last field"), std::string::npos) << e.what();
  }
}

TEST(TrainSplat, BadInput) {
  SplatOptions o = SmallRun(5);
  EXPECT_THROW(TrainSplat(o, TrainingData{}, TempDir("empty")), InputError);
  // Every view held out.
  TrainingData one = SyntheticData(Truth(), 1, 32, 24);
  one.test = {0};
  EXPECT_THROW(TrainSplat(o, one, TempDir("all_test")), InputError);
  // Points behind every camera: a clear error, not a model of nothing.
  TrainingData behind = SyntheticData(Truth(), 4, 32, 24);
  for (auto& v : behind.views) {  // turn every camera away from the scene
    const Rigid3d turn(Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY())), Eigen::Vector3d::Zero());
    v.camera.cam_from_world = turn * v.camera.cam_from_world;
  }
  behind.points = {Eigen::Vector3f(0, 0, 0), Eigen::Vector3f(0.1f, 0, 0)};
  try {
    TrainSplat(o, behind, TempDir("behind"));
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("in front of"), std::string::npos) << e.what();
  }
  // NaN in the points.
  TrainingData nan = SyntheticData(Truth(), 4, 32, 24);
  nan.points = {Eigen::Vector3f(0, 0, std::nanf(""))};
  EXPECT_THROW(TrainSplat(o, nan, TempDir("nan")), InputError);
  // All-black images: a warning, then a model that renders black.
  TrainingData black = SyntheticData(Truth(), 9, 32, 24);
  for (auto& v : black.views) v.load_image = [](std::vector<float>* out) { out->assign(3 * 32 * 24, 0.0f); };
  o.iterations = 30;
  const nlohmann::json m = TrainSplat(o, black, TempDir("black"));
  EXPECT_GT(int(m["gaussians"]), 0);
  // Bad options name the field.
  o.lr_scale = -1;
  try {
    TrainSplat(o, black, TempDir("options"));
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("lr_scale"), std::string::npos);
  }
}

}  // namespace
}  // namespace mavis
