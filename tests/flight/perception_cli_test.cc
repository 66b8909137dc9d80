// `mavis segment` as a user runs it: options outside their documented range are bad input
// (exit code 2, one line on stderr, nothing written).
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "tests/e2e/run_command.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

int Lines(const std::string& s) { return static_cast<int>(std::count(s.begin(), s.end(), '\n')); }

TEST(SegmentCli, RigidnessOutsideOneToThreeIsRefused) {
  if (!fs::exists(MAVIS_BINARY)) GTEST_SKIP() << MAVIS_BINARY << " is not built (target mavis_cli)";
  const fs::path dir = fs::temp_directory_path() / "mavis_segment_cli";
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ofstream(dir / "map.ply") << "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                                    "property float z\nend_header\n0 0 0\n1 0 0\n";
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

}  // namespace
}  // namespace mavis
