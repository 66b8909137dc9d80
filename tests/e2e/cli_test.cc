// The command-line contract: help, version, and one clear line with exit code 2 on bad input.
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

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

// A fresh folder under /tmp for one test, removed at the end.
struct TempDir {
  fs::path path;
  explicit TempDir(const std::string& name)
      : path(fs::temp_directory_path() / ("mavis_cli_" + name + "_" + std::to_string(::getpid()))) {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

// CLI11's own errors: one line (no "Run with --help for more information."), exit code 2.
TEST(Cli, ParseErrorsAreOneLine) {
  const std::pair<const char*, const char*> cases[] = {
      {"status --no-such-flag", "(see mavis status --help)"},
      {"", "(see mavis --help)"},
      {"segment --map x.ply", "--out is required"},
      {"splat train --data x --out y --iterations many", "(see mavis splat train --help)"},
      {"no-such-command", "no-such-command"},
  };
  for (const auto& [args, expected] : cases) {
    const auto r = RunMavis(args);
    EXPECT_EQ(r.exit_code, 2) << args;
    EXPECT_EQ(Lines(r.err), 1) << args << ": " << r.err;
    EXPECT_EQ(r.err.rfind("mavis: error: ", 0), 0u) << args << ": " << r.err;
    EXPECT_NE(r.err.find(expected), std::string::npos) << args << ": " << r.err;
    EXPECT_EQ(r.err.find("Run with --help"), std::string::npos) << args << ": " << r.err;
  }
}

// Messages that quote a path or file bytes stay one line: control characters are escaped.
TEST(Cli, ControlCharactersInMessagesAreEscaped) {
  const auto r = RunMavis("status --work '/nonexistent/a\nb\rc'");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("/nonexistent/a\\nb\\rc"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find('\r'), std::string::npos) << r.err;

  TempDir dir("ctrl");
  std::ofstream(dir.path / "bad.ply") << "ply\nformat ascii 1.0\nelement vertex x\x1b[31m\nproperty float x\nend_header\n";
  const auto p = RunMavis("segment --map " + (dir.path / "bad.ply").string() + " --out " + (dir.path / "seg").string());
  EXPECT_EQ(p.exit_code, 2) << p.err;
  EXPECT_EQ(Lines(p.err), 1) << p.err;
  EXPECT_EQ(p.err.find('\x1b'), std::string::npos) << p.err;
  EXPECT_NE(p.err.find("\\x1b[31m"), std::string::npos) << p.err;
}

// Range checks say the bound, not CLI11's DBL_MAX in full.
TEST(Cli, RangeChecksAreReadable) {
  {
    const auto r = RunMavis("--threads -1 status --work /tmp");
    EXPECT_EQ(r.exit_code, 2);
    EXPECT_EQ(r.err, "mavis: error: --threads: -1 is not >= 0 (see mavis --help)\n");
  }
  TempDir dir("range");
  const std::pair<std::string, std::string> cases[] = {
      {"--threads abc status --work /tmp", "--threads: 'abc' is not a number"},
      {"run x.yaml --parallel-stages -2", "--parallel-stages: -2 is not >= 0"},
      {"niqe synth --out " + (dir.path / "s").string() + " --count 0", "--count: 0 is not >= 1"},
      {"niqe synth --out " + (dir.path / "s").string() + " --width 50", "--width: 50 is not in 96..8192"},
      // Unsigned seeds: CLI11 alone would take -1 as 2^64 - 1.
      {"niqe synth --out " + (dir.path / "s").string() + " --seed -1", "--seed: -1 is not >= 0"},
      {"splat train --data x --out " + (dir.path / "s").string() + " --seed -1", "--seed: -1 is not >= 0"},
      // A global option's error points at the global help.
      {"--threads 1e12 status --work /tmp", "--threads = 1e12 (see mavis --help)"},
  };
  for (const auto& [args, expected] : cases) {
    const auto r = RunMavis(args);
    EXPECT_EQ(r.exit_code, 2) << args;
    EXPECT_EQ(Lines(r.err), 1) << args << ": " << r.err;
    EXPECT_NE(r.err.find(expected), std::string::npos) << args << ": " << r.err;
    EXPECT_EQ(r.err.find("179769"), std::string::npos) << args << ": " << r.err;
    EXPECT_LT(r.err.size(), 160u) << args << ": " << r.err;
  }
  EXPECT_FALSE(fs::exists(dir.path / "s"));
}

// --out (and --work, --log) that cannot be used is the user's input: one line, exit code 2,
// and the file in the way is left alone.
TEST(Cli, UnusableOutputPathsAreBadInput) {
  TempDir dir("out");
  const std::string file = (dir.path / "file").string(), folder = dir.path.string(), x = (dir.path / "x").string();
  std::ofstream(file) << "keep me\n";
  const std::string dir_outs[] = {
      "survey --site " + x + " --out ",
      "capture --site " + x + " --orbit 1 --out ",
      "plan --site " + x + " --out ",
      "fly --site " + x + " --plan " + x + " --out ",
      "localize --log " + x + " --map " + x + " --out ",
      "segment --map " + x + " --out ",
      "triage --log " + x + " --out ",
      "refine --log " + x + " --out ",
      "import --from colmap --in " + x + " --out ",
      "export --to colmap --log " + x + " --out ",
      "site generate --preset small --out ",
      "niqe synth --out ",
      "splat train --data " + x + " --out ",
      "splat render --data " + x + " --model " + x + " --out ",
      "splat train --data " + x + " --out " + x + " --cache ",
      "run " + x + " --work ",
      "demo --work ",
  };
  for (const std::string& command : dir_outs) {
    for (const std::string& out : {file, file + "/", file + "/sub"}) {
      const auto r = RunMavis(command + out);
      EXPECT_EQ(r.exit_code, 2) << command << out << ": " << r.err;
      EXPECT_EQ(Lines(r.err), 1) << command << out << ": " << r.err;
      EXPECT_NE(r.err.find("is not a folder"), std::string::npos) << command << out << ": " << r.err;
    }
  }
  const std::string file_outs[] = {
      "niqe fit " + x + " --out ",
      "site plan --site " + x + " --out ",
      "splat eval --data " + x + " --model " + x + " --out ",
  };
  for (const std::string& command : file_outs) {
    for (const std::string& out : {folder, file + "/sub.json"}) {
      const auto r = RunMavis(command + out);
      EXPECT_EQ(r.exit_code, 2) << command << out << ": " << r.err;
      EXPECT_EQ(Lines(r.err), 1) << command << out << ": " << r.err;
    }
  }
  for (const std::string& log : {std::string("/etc/passwd/x.log"), file + "/x.log", folder}) {
    const auto r = RunMavis("--log " + log + " status --work " + folder);
    EXPECT_EQ(r.exit_code, 2) << log << ": " << r.err;
    EXPECT_EQ(Lines(r.err), 1) << log << ": " << r.err;
    EXPECT_NE(r.err.find("--log"), std::string::npos) << log << ": " << r.err;
  }
  EXPECT_TRUE(fs::is_regular_file(file));
  std::vector<fs::path> left;
  for (const auto& e : fs::directory_iterator(dir.path)) left.push_back(e.path());
  EXPECT_EQ(left, std::vector<fs::path>{fs::path(file)});
}

// A failed `splat train` leaves neither OUT nor OUT/cache (the decoded-image cache) behind
// when it made them, and keeps an OUT that was there before.
TEST(Cli, FailedSplatTrainLeavesNothing) {
  TempDir dir("splat");
  fs::create_directories(dir.path / "data");  // a folder that is no dataset: fails after the cache is made
  {
    const auto r = RunMavis("splat train --data " + (dir.path / "data").string() + " --out " +
                            (dir.path / "new" / "out").string());
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_EQ(Lines(r.err), 1) << r.err;
    EXPECT_FALSE(fs::exists(dir.path / "new"));
  }
  fs::create_directories(dir.path / "old");
  std::ofstream(dir.path / "old" / "notes.txt") << "mine\n";
  {
    const auto r = RunMavis("splat train --data " + (dir.path / "data").string() + " --out " + (dir.path / "old").string());
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_TRUE(fs::exists(dir.path / "old" / "notes.txt"));
    EXPECT_FALSE(fs::exists(dir.path / "old" / "cache"));
  }
  {
    const auto r = RunMavis("splat train --data " + (dir.path / "data").string() + " --out " + (dir.path / "old").string() +
                            " --cache " + (dir.path / "c" / "cache").string());
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_FALSE(fs::exists(dir.path / "c"));
  }
  {
    // A one-Gaussian model, so render gets as far as loading the data (and making OUT/cache).
    std::ofstream model(dir.path / "model.ply");
    model << "ply\nformat ascii 1.0\nelement vertex 1\n";
    for (const char* p : {"x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2", "rot_0",
                          "rot_1", "rot_2", "rot_3"})
      model << "property float " << p << "\n";
    model << "end_header\n0 0 0 0 0 0 0 0 0 0 1 0 0 0\n";
    model.close();
    const auto r = RunMavis("splat render --data " + (dir.path / "data").string() + " --model " +
                            (dir.path / "model.ply").string() + " --out " + (dir.path / "r").string());
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_NE(r.err.find("data"), std::string::npos) << r.err;  // failed on the data, not the model
    EXPECT_FALSE(fs::exists(dir.path / "r"));
  }
}

}  // namespace
}  // namespace mavis
