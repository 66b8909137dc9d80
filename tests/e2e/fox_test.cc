// Real photographs end to end: 14 of fox's photos (../shared/data/fox) imported with their
// COLMAP poses perturbed, then the whole-scene post-flight batch triage → refine → splat →
// report. Checks the refined poses against COLMAP's, the held-out PSNR and the cached rerun.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "tests/e2e/fox_subset.h"
#include "tests/e2e/run_command.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using test::OnlyStageDir;
using test::ReadJson;
using test::RunMavis;

TEST(Fox, RealPhotosImportTriageRefineSplatAndCache) {
  if (!test::HaveFox()) GTEST_SKIP() << test::FoxDir() << " is absent (../shared not beside the checkout)";
  const fs::path dir = fs::temp_directory_path() / "mavis_fox_test";
  ASSERT_TRUE(test::ImportFoxSubset(dir));
  const std::string d = dir.string();
  const nlohmann::json capture = ReadJson(dir / "log" / "capture.json");
  EXPECT_EQ(capture["camera"]["model"], "PINHOLE");  // undistorted on import
  const double radius = capture["import"]["perturbed"]["camera_radius"].get<double>();

  std::ofstream(dir / "batch.yaml") << "name: fox-subset\n"
                                       "log: {path: ./log}\n"
                                       "splat: {iterations: 300, downscale: 2}\n";
  const std::string run = "run " + d + "/batch.yaml --work " + d + "/work";
  const auto first = RunMavis("--quiet " + run);
  ASSERT_EQ(first.exit_code, 0) << first.err;

  // Refine: every kept frame refined or given a reason; COLMAP's poses recovered from the
  // perturbed start (2 % of the radius, 1 deg) to the bounds once the gauge is aligned.
  const nlohmann::json refine = ReadJson(OnlyStageDir(dir / "work", "refine") / "metrics.json");
  EXPECT_EQ(refine["refined"].get<int>() + static_cast<int>(refine["unrefined"].size()),
            refine["kept_by_triage"].get<int>());
  for (const auto& u : refine["unrefined"]) EXPECT_FALSE(u["reason"].get<std::string>().empty()) << u;
  EXPECT_GE(refine["refined"].get<int>(), 10) << refine.dump();
  EXPECT_LT(refine["reprojection"]["mean_px"].get<double>(), 1.0);
  const nlohmann::json& aligned = refine["accuracy"]["refined_aligned"];
  EXPECT_LT(aligned["median_m"].get<double>(), 0.005 * radius) << aligned;
  EXPECT_LT(aligned["median_deg"].get<double>(), 0.1) << aligned;
  // Unaligned, what the priors' mean is off by stays (24 % of the perturbation here).
  const nlohmann::json& raw = refine["accuracy"]["refined"];
  EXPECT_LT(raw["median_m"].get<double>(), 0.5 * refine["accuracy"]["prior"]["median_m"].get<double>()) << raw;
  EXPECT_EQ(refine["scene"]["units"], "scene");

  // Splat: the whole scene, scored on the held-out photo. 300 iterations at 266 x 475 gave
  // 24.6 dB (aligned pose error 0.08 % of the radius, 0.05 deg); the floor catches a broken
  // pipeline, not a small regression.
  const nlohmann::json splat = ReadJson(OnlyStageDir(dir / "work", "splat/0") / "metrics.json");
  EXPECT_GE(splat["test_views"].get<int>(), 1);
  EXPECT_GE(splat["psnr"].get<double>(), 20.0) << splat["psnr"];

  const auto second = RunMavis(run);
  ASSERT_EQ(second.exit_code, 0) << second.err;
  EXPECT_NE(second.out.find("(4 cached, 0 run)"), std::string::npos) << second.out;
}

}  // namespace
}  // namespace mavis
