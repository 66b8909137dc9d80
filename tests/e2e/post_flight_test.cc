// A post-flight batch (`log:` source) on a scripted capture log: triage → refine → splat →
// report run to the end, the second run is all cached, and a bad log path stops before any work.
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "tests/e2e/run_command.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using test::RunMavis;

std::string ReadText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

TEST(PostFlight, LogBatchRunsTriageRefineSplatAndCaches) {
  const fs::path dir = fs::temp_directory_path() / "mavis_post_flight_test";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string d = dir.string();
  ASSERT_EQ(RunMavis("--quiet site generate --preset small --seed 1 --out " + d + "/site").exit_code, 0);
  const auto capture = RunMavis("--quiet capture --site " + d + "/site --orbit 101 --out " + d +
                                "/log --width 320 --height 240 --fps 0.5 --subframes 2 --no-lidar --no-imu "
                                "--pose-noise 0.05,1 --seed 3");
  ASSERT_EQ(capture.exit_code, 0) << capture.err;

  // site.json lists the true instances in the instances.json layout, as a survey would.
  std::ofstream(dir / "batch.yaml") << "name: post-flight\n"
                                       "log:\n  path: ./log\n  instances: ./site/site.json\n  site: ./site\n"
                                       "instances:\n  classes: [column]\n  max: 1\n"
                                       "refine:\n  matching:\n    max_pairs_per_image: 6\n"
                                       "splat:\n  iterations: 1000\n  downscale: 1\n  max_gaussians: 20000\n";
  const std::string run = "run " + d + "/batch.yaml --work " + d + "/work";
  const auto first = RunMavis("--quiet " + run);
  ASSERT_EQ(first.exit_code, 0) << first.err;
  EXPECT_NE(first.out.find("report: "), std::string::npos) << first.out;
  // The model is scored, not only written: held-out PSNR above a floor. 1000 iterations at
  // 320 x 240, full frame (walls included, 4 held-out views) from a 5 cm / 1 deg pose prior gave
  // 14.7-18.0 dB: the splat seed alone moves it by 2.7 dB (14.7 and 17.4 dB on the same refined
  // poses), as does refine's scene depth (estimated 1.8 m or 2.5 m, same pose accuracy). 200
  // iterations gave 12.1 dB and a broken pipeline far less, so the floor sits at 13 dB, below
  // that spread: a regression floor, not a quality goal.
  int models = 0;
  for (const auto& e : fs::recursive_directory_iterator(dir / "work" / "splat")) {
    if (e.path().filename() != "metrics.json" || !fs::exists(e.path().parent_path() / "model.ply")) continue;
    ++models;
    std::ifstream in(e.path());
    const nlohmann::json metrics = nlohmann::json::parse(in);
    EXPECT_GE(metrics.at("psnr").get<double>(), 13.0) << metrics.dump();
    EXPECT_GE(metrics.at("test_views").get<int>(), 1);
  }
  EXPECT_EQ(models, 1);

  const auto second = RunMavis(run);
  ASSERT_EQ(second.exit_code, 0) << second.err;
  EXPECT_NE(second.out.find("(4 cached, 0 run)"), std::string::npos) << second.out;

  // A damaged cached file is found (status says so), redone by the next run, never used.
  fs::path quality_csv;
  for (const auto& e : fs::recursive_directory_iterator(dir / "work" / "triage"))
    if (e.path().filename() == "quality.csv") quality_csv = e.path();
  ASSERT_FALSE(quality_csv.empty());
  const std::string csv = ReadText(quality_csv);
  fs::resize_file(quality_csv, csv.size() / 2);
  const auto status = RunMavis("status --work " + d + "/work");
  ASSERT_EQ(status.exit_code, 0) << status.err;
  EXPECT_NE(status.out.find("damaged"), std::string::npos) << status.out;
  const auto third = RunMavis("--quiet " + run);
  ASSERT_EQ(third.exit_code, 0) << third.err;
  EXPECT_NE(third.err.find("[triage] cached result is damaged (quality.csv has"), std::string::npos) << third.err;
  EXPECT_NE(third.out.find("(3 cached, 1 run)"), std::string::npos) << third.out;
  EXPECT_EQ(ReadText(quality_csv), csv);  // redone, and the same as before

  std::ofstream(dir / "bad.yaml") << "log:\n  path: ./no_such_log\n  instances: ./site/site.json\n";
  const auto bad = RunMavis("run " + d + "/bad.yaml --work " + d + "/bad_work");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("log.path"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(dir / "bad_work"));  // refused before the work folder was made
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mavis
