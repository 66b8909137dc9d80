// `mavis demo` twice: the first run flies the whole site and models one column, the second finds
// every stage cached and `mavis status` then lists every stage as cached.
#include <chrono>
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

double Seconds(const std::chrono::steady_clock::time_point& t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

TEST(Demo, SecondRunIsAllCached) {
  const fs::path work = fs::temp_directory_path() / "mavis_demo_test";
  fs::remove_all(work);
  auto t0 = std::chrono::steady_clock::now();
  const auto first = RunMavis("--quiet demo --work " + work.string());
  const double first_s = Seconds(t0);
  ASSERT_EQ(first.exit_code, 0) << first.err;
  EXPECT_NE(first.out.find("report: "), std::string::npos) << first.out;
  EXPECT_TRUE(fs::exists(work / "report"));
  // The modelled column is scored, full frame and inside its mask (the simulator's instance
  // images), against floors below the spread of this flight's runs (20.8-22.6 dB full frame,
  // 27.2-31.0 dB masked, SSIM 0.69 at 2000 iterations, 320 x 240; README).
  int models = 0;
  for (const auto& e : fs::recursive_directory_iterator(work / "splat"))
    if (e.path().filename() == "metrics.json" && fs::exists(e.path().parent_path() / "model.ply")) {
      ++models;
      std::ifstream in(e.path());
      const nlohmann::json m = nlohmann::json::parse(in);
      EXPECT_GE(m.at("psnr").get<double>(), 19.5) << m.dump();
      EXPECT_GE(m.at("psnr_masked").get<double>(), 25.0) << m.dump();
      EXPECT_GE(m.at("ssim").get<double>(), 0.6) << m.dump();
      EXPECT_GE(m.at("test_views").get<int>(), 3);
    }
  EXPECT_EQ(models, 1);
  // The flight scanned every instance of the site without touching it (flight.json), and saw at
  // least 95 % of what a camera in the safe band can see of each (coverage_observable). Of the
  // whole surface, columns reach 95 % too; walls are held to 94 %: planned from the segmented
  // instances, the north wall's strip behind its upper pipe run stays at 94.3 % (docs/flight.md).
  int flights = 0;
  for (const auto& e : fs::recursive_directory_iterator(work / "fly"))
    if (e.path().filename() == "flight.json") {
      ++flights;
      std::ifstream in(e.path());
      const nlohmann::json flight = nlohmann::json::parse(in);
      EXPECT_EQ(flight["collisions"], 0);
      EXPECT_EQ(flight["instances"].size(), 10u);
      for (const auto& i : flight["instances"]) {
        EXPECT_TRUE(i["scanned"].get<bool>()) << i["id"];
        EXPECT_GE(i["coverage_observable"].get<double>(), 0.95) << i["id"];
        EXPECT_GE(i["coverage"].get<double>(), i["class"] == "column" ? 0.95 : 0.94) << i["id"];
      }
    }
  EXPECT_EQ(flights, 1);
  bool report_has_flight = false;
  for (const auto& e : fs::recursive_directory_iterator(work / "report"))
    if (e.path().filename() == "index.html") {
      std::ifstream in(e.path());
      const std::string html((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      report_has_flight = html.find("<h2>Flight</h2>") != std::string::npos;
    }
  EXPECT_TRUE(report_has_flight);

  t0 = std::chrono::steady_clock::now();
  const auto second = RunMavis("demo --work " + work.string());
  const double second_s = Seconds(t0);
  ASSERT_EQ(second.exit_code, 0) << second.err;
  EXPECT_NE(second.out.find(" 0 run)"), std::string::npos) << second.out;
  // Timings are recorded, not asserted: benchmarks/pipeline/demo_cache.sh measures the ratio.
  RecordProperty("first_seconds", std::to_string(first_s));
  RecordProperty("second_seconds", std::to_string(second_s));

  const auto status = RunMavis("status --work " + work.string());
  ASSERT_EQ(status.exit_code, 0) << status.err;
  EXPECT_EQ(status.out.find("missing"), std::string::npos) << status.out;
  EXPECT_EQ(status.out.find("stale"), std::string::npos) << status.out;
  EXPECT_NE(status.out.find("splat/"), std::string::npos) << status.out;
}

}  // namespace
}  // namespace mavis
