// The command-line contract: help, version, and one clear line with exit code 2 on bad input.
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "tests/e2e/run_command.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using test::RunMavis;

int Lines(const std::string& s) { return static_cast<int>(std::count(s.begin(), s.end(), '\n')); }

TEST(Cli, HelpListsEveryCommand) {
  const auto r = RunMavis("--help");
  EXPECT_EQ(r.exit_code, 0);
  for (const char* command : {"demo", "run", "status", "site", "survey", "capture", "segment", "plan", "niqe", "triage",
                              "refine", "splat", "import", "export"}) {
    EXPECT_NE(r.out.find(std::string("  ") + command), std::string::npos) << command << " missing from:\n" << r.out;
  }
}

TEST(Cli, EveryCommandHasHelp) {
  for (const char* command : {"demo", "run", "status", "niqe", "triage", "segment", "refine", "import", "export"}) {
    const auto r = RunMavis(std::string(command) + " --help");
    EXPECT_EQ(r.exit_code, 0) << command;
    EXPECT_NE(r.out.find("Usage"), std::string::npos) << command;
  }
}

TEST(Cli, Version) {
  const auto r = RunMavis("--version");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_EQ(r.out.rfind("mavis ", 0), 0u) << r.out;
}

TEST(Cli, UnknownFlagIsExitCode2) {
  const auto r = RunMavis("status --no-such-flag");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_FALSE(r.err.empty());
}

TEST(Cli, NoCommandIsExitCode2) { EXPECT_EQ(RunMavis("").exit_code, 2); }

TEST(Cli, MissingFilesAreOneLineAndExitCode2) {
  for (const char* args : {"run /nonexistent/batch.yaml", "status --work /nonexistent/work",
                           "segment --map /nonexistent/map.ply --out /tmp/mavis_cli_never"}) {
    const auto r = RunMavis(args);
    EXPECT_EQ(r.exit_code, 2) << args << ": " << r.err;
    EXPECT_EQ(Lines(r.err), 1) << args << ": " << r.err;
  }
  EXPECT_FALSE(fs::exists("/tmp/mavis_cli_never"));
}

TEST(Cli, BadConfigKeyNamesTheKey) {
  const fs::path dir = fs::temp_directory_path() / "mavis_cli_config";
  fs::create_directories(dir);
  std::ofstream(dir / "bad.yaml") << "site: {preset: small}\nsplatt: {iterations: 10}\n";
  const auto r = RunMavis("run " + (dir / "bad.yaml").string() + " --work " + (dir / "work").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("unknown key 'splatt'"), std::string::npos) << r.err;
  EXPECT_EQ(Lines(r.err), 1) << r.err;
}

TEST(Cli, InstanceIdsAreWholeNumbers) {
  const auto r = RunMavis("triage --log " + fs::temp_directory_path().string() + " --instances 101,2.5");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--instances: '2.5' is not a whole number in '101,2.5'"), std::string::npos) << r.err;
  EXPECT_EQ(Lines(r.err), 1) << r.err;
}

TEST(Cli, BadThreadsValue) {
  const auto r = RunMavis("--threads -3 status --work /tmp");
  EXPECT_EQ(r.exit_code, 2);
}

}  // namespace
}  // namespace mavis
