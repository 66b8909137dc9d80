#include "splatting/trainer.h"

#include <filesystem>
#include <fstream>
#include <sstream>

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

TEST(TrainSplat, ResumeEqualsAnUninterruptedRun) {
  const TrainingData data = SyntheticData(Truth(), 10, 48, 32);
  SplatOptions o = SmallRun(100);
  o.densify_every = 20, o.densify_from = 20, o.opacity_reset_every = 40, o.max_gaussians = 1000;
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
