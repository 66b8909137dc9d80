// `mavis splat train|render|eval` as a user runs them, on a tiny capture log: every command
// writes a view's render the same way, and views are held out by name.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/fs.h"
#include "core/image.h"
#include "datasets/capture_log.h"
#include "splatting/trainer.h"
#include "tests/e2e/run_command.h"
#include "tests/splatting/test_scene.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using test::RunMavis;

// A capture log of 8 frames, 48 x 32, of a seeded scene; returns the views' names in log order.
std::vector<std::string> WriteLog(const fs::path& dir) {
  const int w = 48, h = 32;
  Gaussians truth = testing::RandomGaussians<float>(80, 9, 0.7, 0.12, 0.0);
  CaptureLogWriter writer(dir);
  for (int i = 0; i < 8; ++i) {
    CaptureFrame f;
    f.id = i;
    f.timestamp = 0.1 * i;
    RasterCamera rc = testing::TestCamera(w, h, 40);
    rc.cam_from_world = testing::OrbitCamFromWorld(0.6 * i, 3.0, 0.3);
    f.world_from_cam = rc.cam_from_world.Inverse();
    std::vector<float> image(3 * w * h);
    RasterState<float> state;
    const float bg[3] = {0.2f, 0.2f, 0.2f};
    RasterizeForward(truth, rc, 0, bg, &state, image.data());
    writer.AddFrame(f, RenderToBgr8(image, w, h));
  }
  CaptureLog meta;
  meta.camera = Camera::Pinhole(w, h, 40, 40, w / 2.0 - 0.5, h / 2.0 - 0.5);
  meta.source = "test";
  writer.Finish(meta);
  std::vector<std::string> names;
  for (const CaptureFrame& f : ReadCaptureLog(dir).frames) names.push_back(fs::path(f.image).stem().string());
  return names;
}

class SplatCli : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(MAVIS_BINARY)) GTEST_SKIP() << MAVIS_BINARY << " is not built (target mavis_cli)";
    dir_ = fs::temp_directory_path() / "mavis_splat_cli" / ::testing::UnitTest::GetInstance()->current_test_info()->name();
    fs::remove_all(dir_);
    names_ = WriteLog(dir_ / "log");
  }
  std::string Train(const std::string& out, const std::string& extra) const {
    return "--quiet splat train --data " + (dir_ / "log").string() + " --out " + (dir_ / out).string() +
           " --iterations 30 --random-init 300 --cache " + (dir_ / "cache").string() + " " + extra;
  }
  fs::path dir_;
  std::vector<std::string> names_;
};

TEST_F(SplatCli, TrainAndRenderWriteTheSamePng) {
  const auto t = RunMavis(Train("train", "--test-every 4"));
  ASSERT_EQ(t.exit_code, 0) << t.err;
  const auto r = RunMavis("--quiet splat render --data " + (dir_ / "log").string() + " --model " +
                          (dir_ / "train" / "model.ply").string() + " --out " + (dir_ / "render").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const std::string& view : {names_[0], names_[4]}) {
    const fs::path a = dir_ / "train" / "renders" / (view + ".png"), b = dir_ / "render" / "renders" / (view + ".png");
    ASSERT_TRUE(fs::exists(a) && fs::exists(b)) << a << " " << b;
    EXPECT_TRUE(ReadTextFile(a) == ReadTextFile(b)) << view << ": train and render wrote different PNGs";
  }
  EXPECT_TRUE(fs::exists(dir_ / "render" / "renders" / (names_[1] + ".png")));  // render does every view
  // --help names the folder it writes and does not say "train" about --downscale.
  const auto help = RunMavis("splat render --help");
  EXPECT_NE(help.out.find("OUT/renders/<view>.png"), std::string::npos) << help.out;
  EXPECT_EQ(help.out.find("Train at"), std::string::npos) << help.out;
}

TEST_F(SplatCli, NamedViewsAreHeldOutInTrainAndEval) {
  std::ofstream(dir_ / "test.txt") << names_[2] << "\n" << names_[5] << "\n\n";
  const auto t = RunMavis(Train("train", "--test-views @" + (dir_ / "test.txt").string()));
  ASSERT_EQ(t.exit_code, 0) << t.err;
  const nlohmann::json m = nlohmann::json::parse(ReadTextFile(dir_ / "train" / "metrics.json"));
  EXPECT_EQ(m["test_views"], 2);
  EXPECT_EQ(m["train_views"], 6);
  std::set<std::string> held;
  for (const auto& v : m["views"]) held.insert(v["view"].get<std::string>());
  EXPECT_EQ(held, (std::set<std::string>{names_[2], names_[5]}));
  EXPECT_EQ(m["options"]["test_views"], nlohmann::json({names_[2], names_[5]}));

  // eval: any model against any views, named on the command line.
  const std::string eval = "--quiet splat eval --data " + (dir_ / "log").string() + " --model " +
                           (dir_ / "train" / "model.ply").string() + " --cache " + (dir_ / "cache").string();
  const auto e = RunMavis(eval + " --test-views " + names_[2] + "," + names_[5]);
  ASSERT_EQ(e.exit_code, 0) << e.err;
  const nlohmann::json em = nlohmann::json::parse(e.out);
  EXPECT_EQ(em["test_views"], 2);
  EXPECT_NEAR(double(em["psnr"]), double(m["psnr"]), 1e-9);  // the same views, the same figure
  const auto one = RunMavis(eval + " --test-views " + names_[7]);
  ASSERT_EQ(one.exit_code, 0) << one.err;
  EXPECT_EQ(nlohmann::json::parse(one.out)["views"][0]["view"], names_[7]);

  // Unknown names: one line naming them, nothing written.
  const auto bad = RunMavis(Train("bad", "--test-views " + names_[1] + ",nosuchview,other"));
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
  EXPECT_EQ(std::count(bad.err.begin(), bad.err.end(), '\n'), 1) << bad.err;
  EXPECT_NE(bad.err.find("nosuchview, other"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(dir_ / "bad"));
  const auto bad_eval = RunMavis(eval + " --test-views nosuchview");
  EXPECT_EQ(bad_eval.exit_code, 2) << bad_eval.err;
  EXPECT_NE(bad_eval.err.find("nosuchview"), std::string::npos) << bad_eval.err;
  const auto no_file = RunMavis(eval + " --test-views @" + (dir_ / "missing.txt").string());
  EXPECT_EQ(no_file.exit_code, 2) << no_file.err;
  EXPECT_NE(no_file.err.find("missing.txt"), std::string::npos) << no_file.err;
}

}  // namespace
}  // namespace mavis
