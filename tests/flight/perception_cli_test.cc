// `mavis segment` as a user runs it: options outside their documented range, unknown or of the
// wrong kind are bad input (exit code 2, one line on stderr, nothing written); an imported
// S3DIS room is both its map and its truth.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <utility>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/fs.h"
#include "tests/datasets/s3dis_room.h"
#include "tests/e2e/run_command.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

int Lines(const std::string& s) { return static_cast<int>(std::count(s.begin(), s.end(), '\n')); }

fs::path FreshDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

void WriteTinyMap(const fs::path& path) {
  std::ofstream(path) << "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                         "property float z\nend_header\n0 0 0\n1 0 0\n";
}

TEST(SegmentCli, RigidnessOutsideOneToThreeIsRefused) {
  if (!fs::exists(MAVIS_BINARY)) GTEST_SKIP() << MAVIS_BINARY << " is not built (target mavis_cli)";
  const fs::path dir = FreshDir("mavis_segment_cli");
  WriteTinyMap(dir / "map.ply");
  const std::string args = "--quiet segment --map " + (dir / "map.ply").string() + " --out " + (dir / "out").string();
  for (const char* rigidness : {"7", "0", "4"}) {
    const test::CommandResult r = test::RunMavis(args + " --rigidness " + rigidness);
    EXPECT_EQ(r.exit_code, 2) << rigidness << ": " << r.err;
    EXPECT_EQ(Lines(r.err), 1) << r.err;
    EXPECT_NE(r.err.find(std::string("--rigidness: ") + rigidness + " is not in 1..3"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir / "out")) << rigidness;
  }
  const test::CommandResult ok = test::RunMavis(args + " --rigidness 2");
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_TRUE(fs::exists(dir / "out" / "segments.ply"));
  fs::remove_all(dir);
}

TEST(SegmentCli, EveryOptionIsReachableAndBadOnesFailInOneLine) {
  if (!fs::exists(MAVIS_BINARY)) GTEST_SKIP() << MAVIS_BINARY << " is not built (target mavis_cli)";
  const fs::path dir = FreshDir("mavis_segment_cli_options");
  WriteTinyMap(dir / "map.ply");
  std::ofstream(dir / "options.json") << R"({"roof_band": 0.3, "wall_min_fill": 0.5, "csf": {"cloth_resolution": 0.25}})";
  std::ofstream(dir / "typo.json") << R"({"csf": {"cloth_resolutoin": 0.25}})";
  std::ofstream(dir / "kind.json") << R"({"csf": {"iterations": 2.5}})";
  std::ofstream(dir / "list.json") << "[1, 2]";
  std::ofstream(dir / "broken.json") << "{\"roof_band\": ";
  const std::string args = "--quiet segment --map " + (dir / "map.ply").string() + " --out " + (dir / "out").string();
  const std::pair<std::string, std::string> bad[] = {
      {"--set roof_bnd=0.3", "--set: unknown option 'roof_bnd' (known: "},
      {"--set csf.cloth=0.3", "--set: unknown option 'csf.cloth' (known in csf: "},
      {"--set csf=0.3", "--set: 'csf' is a group of options"},
      {"--set roof_band", "--set: 'roof_band' is not KEY=VALUE"},
      {"--set roof_band=deep", "--set: roof_band: 'deep' is not a number"},
      {"--set csf.iterations=2.5", "--set: csf.iterations must be a whole number"},
      {"--set csf.slope_smoothing=yes", "--set: csf.slope_smoothing: 'yes' is not a number, true/false"},
      {"--set roof_band=-1", "segment.roof_band must be finite and >= 0, got -1"},
      {"--roof-band -0.5", "segment.roof_band must be finite and >= 0, got -0.5"},
      {"--options " + (dir / "typo.json").string(), "typo.json: segment.csf: unknown option 'cloth_resolutoin'"},
      {"--options " + (dir / "kind.json").string(), "kind.json: segment.csf.iterations must be a whole number"},
      {"--options " + (dir / "list.json").string(), "list.json: must be a JSON object of segment options"},
      {"--options " + (dir / "broken.json").string(), "broken.json: not valid JSON"},
      {"--options " + (dir / "absent.json").string(), "--options"},
  };
  for (const auto& [flags, message] : bad) {
    const test::CommandResult r = test::RunMavis(args + " " + flags);
    EXPECT_EQ(r.exit_code, 2) << flags << ": " << r.err;
    EXPECT_EQ(Lines(r.err), 1) << flags << ": " << r.err;
    EXPECT_NE(r.err.find(message), std::string::npos) << flags << ": " << r.err;
    EXPECT_FALSE(fs::exists(dir / "out")) << flags;
  }
  // The file, then the flags, then --set in order; what was used is in the output.
  const test::CommandResult ok = test::RunMavis(args + " --options " + (dir / "options.json").string() +
                                                " --roof-band 0.4 --set csf.rigidness=2 --set wall_min_fill=0.6 "
                                                "--set csf.slope_smoothing=false --set wall_min_fill=0.7");
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  const nlohmann::json options = nlohmann::json::parse(ok.out).at("options");
  EXPECT_EQ(options["roof_band"], 0.4);
  EXPECT_EQ(options["wall_min_fill"], 0.7);
  EXPECT_EQ(options["csf"]["cloth_resolution"], 0.25);
  EXPECT_EQ(options["csf"]["rigidness"], 2);
  EXPECT_EQ(options["csf"]["slope_smoothing"], false);
  EXPECT_EQ(options["voxel_size"], 0.15);

  // Every field, nested ones included, takes --set (here its default, which must come back).
  const test::CommandResult plain = test::RunMavis(args);
  ASSERT_EQ(plain.exit_code, 0) << plain.err;
  const nlohmann::json defaults = nlohmann::json::parse(plain.out).at("options");
  std::string sets;
  const nlohmann::json flat = defaults.flatten();
  for (const auto& [pointer, value] : flat.items()) {
    std::string key = pointer.substr(1);
    std::replace(key.begin(), key.end(), '/', '.');
    sets += " --set " + key + "=" + value.dump();
  }
  EXPECT_GT(flat.size(), 30u) << sets;  // 39 fields today (28 and csf's 11)
  const test::CommandResult all = test::RunMavis(args + sets);
  ASSERT_EQ(all.exit_code, 0) << all.err;
  EXPECT_EQ(nlohmann::json::parse(all.out).at("options"), defaults);
  fs::remove_all(dir);
}

TEST(SegmentCli, AnImportedS3disRoomIsMapAndTruth) {
  if (!fs::exists(MAVIS_BINARY)) GTEST_SKIP() << MAVIS_BINARY << " is not built (target mavis_cli)";
  const fs::path dir = FreshDir("mavis_segment_cli_s3dis");
  std::map<std::string, int> counts;
  const fs::path room = test::WriteS3disRoom(dir, &counts);
  const fs::path cloud = dir / "office_1.ply";
  const test::CommandResult imported = test::RunMavis("--quiet import-cloud --s3dis " + room.string() + " --out " + cloud.string());
  ASSERT_EQ(imported.exit_code, 0) << imported.err;
  const nlohmann::json summary = nlohmann::json::parse(imported.out);
  int total = 0;
  for (const auto& [file, n] : counts) total += n;
  EXPECT_EQ(summary["points"], total);
  EXPECT_EQ(summary["instances"].size(), 7u);  // ground, roof, a column, four walls
  EXPECT_EQ(summary["unknown_classes"], nlohmann::json::array({"lamp"}));

  const test::CommandResult r = test::RunMavis("--quiet segment --map " + cloud.string() + " --truth " + cloud.string() +
                                               " --out " + (dir / "seg").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // The truth arrives whole; how well the room is segmented is the perception tests' business
  // (on this room: ground F1 0.997, roof 0.938, 4 of 4 walls, the column missed).
  const nlohmann::json metrics = nlohmann::json::parse(ReadTextFile(dir / "seg" / "metrics.json")).at("metrics");
  EXPECT_EQ(metrics["ground"]["points"], counts["floor_1.txt"]) << metrics.dump(1);
  EXPECT_EQ(metrics["roof"]["points"], counts["ceiling_1.txt"] + counts["beam_1.txt"]) << metrics.dump(1);
  EXPECT_EQ(metrics["wall"]["truth"], 4) << metrics.dump(1);
  EXPECT_EQ(metrics["column"]["truth"], 1) << metrics.dump(1);
  EXPECT_GE(metrics["ground"]["f1"].get<double>(), 0.9) << metrics.dump(1);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mavis
