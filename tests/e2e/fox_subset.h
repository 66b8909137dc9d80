// Real photographs for end-to-end tests: consecutive photos of ../shared/data/fox copied with
// their transforms.json entries, and readers for a work folder's stage results.
#pragma once

#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "tests/e2e/run_command.h"

namespace mavis::test {

inline nlohmann::json ReadJson(const std::filesystem::path& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

// The only result folder of a stage (`WORK/<id>/<key>/`).
inline std::filesystem::path OnlyStageDir(const std::filesystem::path& work, const std::string& id) {
  std::filesystem::path found;
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator(work / id)) {
    if (e.is_directory() && e.path().filename().string()[0] != '.') found = e.path(), ++n;
  }
  EXPECT_EQ(n, 1) << work / id;
  return found;
}

inline std::filesystem::path FoxDir() { return std::filesystem::path(MAVIS_SHARED_DIR) / "data" / "fox"; }

// Copies photos [first, first + count) of fox and their frames into OUT (images/, transforms.json).
inline void MakeFoxSubset(const std::filesystem::path& out, std::size_t first, std::size_t count) {
  std::filesystem::create_directories(out / "images");
  nlohmann::json transforms = ReadJson(FoxDir() / "transforms.json");
  nlohmann::json frames = nlohmann::json::array();
  for (std::size_t i = first; i < first + count; ++i) {
    const nlohmann::json& f = transforms["frames"][i];
    const std::string path = f["file_path"].get<std::string>();
    std::filesystem::copy_file(FoxDir() / path, out / path);
    frames.push_back(f);
  }
  transforms["frames"] = frames;
  std::ofstream(out / "transforms.json") << transforms.dump(2);
}

inline bool HaveFox() { return std::filesystem::is_regular_file(FoxDir() / "transforms.json"); }

// Empties DIR, copies photos 10..23 of fox into DIR/subset and imports them into DIR/log with
// COLMAP's poses perturbed (2 % of the radius, 1 deg, seed 3). False, with a test failure, when
// the import fails.
inline bool ImportFoxSubset(const std::filesystem::path& dir) {
  std::filesystem::remove_all(dir);
  // 14 consecutive photos: enough overlap to refine, few enough for a test.
  MakeFoxSubset(dir / "subset", 10, 14);
  const std::string d = dir.string();
  const auto import = RunMavis("--quiet import --from nerfstudio --in " + d + "/subset --out " + d +
                               "/log --perturb 2%,1 --seed 3");
  EXPECT_EQ(import.exit_code, 0) << import.err;
  return import.exit_code == 0;
}

}  // namespace mavis::test
