// Results that repeat: the same small batch on real photos (14 of fox's, triage → refine →
// splat with densification and pose correction → report) run three times in fresh work folders,
// twice at --threads 2 and once at --threads 1. Every output of every stage must be identical
// byte for byte (SHA-256 from the manifests), leaving out only what records time: metrics.json
// and the report's index.html; metrics.json's other entries (PSNR included) must match exactly.
#include <filesystem>
#include <fstream>
#include <map>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "tests/e2e/fox_subset.h"
#include "tests/e2e/run_command.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using test::ReadJson;
using test::RunMavis;

// Stage id -> (output path -> SHA-256), from every manifest of a work folder.
std::map<std::string, std::map<std::string, std::string>> Outputs(const fs::path& work) {
  std::map<std::string, std::map<std::string, std::string>> out;
  for (const auto& e : fs::recursive_directory_iterator(work)) {
    if (e.path().filename() != "manifest.json") continue;
    const nlohmann::json m = ReadJson(e.path());
    const std::string stage = fs::relative(e.path().parent_path().parent_path(), work).string();
    for (const auto& o : m["outputs"]) out[stage][o["path"].get<std::string>()] = o["sha256"].get<std::string>();
  }
  return out;
}

// metrics.json without the keys that time things.
nlohmann::json Untimed(nlohmann::json j) {
  if (j.is_object()) {
    nlohmann::json kept = nlohmann::json::object();
    for (auto& [key, value] : j.items()) {
      if (key == "seconds" || key == "peak_memory_mb" || key.find("time") != std::string::npos) continue;
      kept[key] = Untimed(value);
    }
    return kept;
  }
  if (j.is_array()) {
    for (auto& v : j) v = Untimed(v);
  }
  return j;
}

TEST(Repeat, TheSameBatchGivesTheSameBytesAtAnyThreadCount) {
  if (!test::HaveFox()) GTEST_SKIP() << test::FoxDir() << " is absent (../shared not beside the checkout)";
  const fs::path dir = fs::temp_directory_path() / "mavis_repeat_test";
  ASSERT_TRUE(test::ImportFoxSubset(dir));
  const std::string d = dir.string();
  // Past densify_from and pose_from (500), so densification and pose gradients are covered.
  std::ofstream(dir / "batch.yaml") << "name: repeat\n"
                                       "log: {path: ./log}\n"
                                       "splat: {iterations: 700, downscale: 4}\n";
  const std::vector<std::pair<std::string, int>> runs = {{"a", 2}, {"b", 2}, {"c", 1}};
  for (const auto& [name, threads] : runs) {
    const auto r = RunMavis("--quiet --threads " + std::to_string(threads) + " run " + d + "/batch.yaml --work " + d +
                            "/work_" + name);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  const auto reference = Outputs(dir / "work_a");
  ASSERT_GE(reference.size(), 4u);  // triage, refine, splat/0, report
  for (const auto& [name, threads] : runs) {
    const auto outputs = Outputs(dir / ("work_" + name));
    ASSERT_EQ(outputs.size(), reference.size()) << name;
    for (const auto& [stage, files] : reference) {
      ASSERT_TRUE(outputs.count(stage)) << name << ": no " << stage;
      for (const auto& [path, sha] : files) {
        if (path == "metrics.json" || path == "index.html") continue;
        EXPECT_EQ(outputs.at(stage).count(path) ? outputs.at(stage).at(path) : "", sha)
            << "run " << name << " (--threads " << threads << "): " << stage << "/" << path << " differs";
      }
    }
  }
  for (const auto& [name, threads] : runs) {
    for (const auto& [stage, files] : reference) {
      if (!files.count("metrics.json")) continue;
      const auto find = [&](const std::string& work) {
        for (const auto& e : fs::directory_iterator(dir / work / stage))
          if (e.is_directory() && fs::exists(e.path() / "metrics.json")) return ReadJson(e.path() / "metrics.json");
        return nlohmann::json();
      };
      // Paths name the work folder: compared with it taken out.
      const auto text = [&](const std::string& work) {
        std::string t = Untimed(find(work)).dump(1);
        for (std::size_t at; (at = t.find(d + "/" + work)) != std::string::npos;) t.replace(at, d.size() + 1 + work.size(), "WORK");
        return t;
      };
      EXPECT_EQ(text("work_" + name), text("work_a")) << name << ": " << stage << "/metrics.json";
    }
  }
}

}  // namespace
}  // namespace mavis
