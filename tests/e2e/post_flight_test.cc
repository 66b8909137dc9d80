// A post-flight batch (`log:` source) on a scripted capture log: triage → refine → splat →
// report run to the end, the second run is all cached, and a bad log path stops before any work.
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "tests/e2e/run_command.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using test::RunMavis;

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
                                       "splat:\n  iterations: 200\n  downscale: 1\n  max_gaussians: 20000\n";
  const std::string run = "run " + d + "/batch.yaml --work " + d + "/work";
  const auto first = RunMavis("--quiet " + run);
  ASSERT_EQ(first.exit_code, 0) << first.err;
  EXPECT_NE(first.out.find("report: "), std::string::npos) << first.out;
  bool has_model = false;
  for (const auto& e : fs::recursive_directory_iterator(dir / "work" / "splat"))
    has_model = has_model || e.path().filename() == "model.ply";
  EXPECT_TRUE(has_model);

  const auto second = RunMavis(run);
  ASSERT_EQ(second.exit_code, 0) << second.err;
  EXPECT_NE(second.out.find("(4 cached, 0 run)"), std::string::npos) << second.out;

  std::ofstream(dir / "bad.yaml") << "log:\n  path: ./no_such_log\n  instances: ./site/site.json\n";
  const auto bad = RunMavis("run " + d + "/bad.yaml --work " + d + "/bad_work");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("log.path"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(dir / "bad_work" / "triage"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mavis
