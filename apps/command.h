// How a `mavis` subcommand plugs in: a file in apps/ registers itself with MAVIS_COMMAND.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <CLI/CLI.hpp>

namespace mavis {

// `setup` adds one or more subcommands (options and callback) to the root app. `order` sorts
// them in --help along the data flow: 10 formats, 20 site/sensors, 30 perception,
// 40 planning/flight, 50 quality, 60 recon, 70 splatting, 90 pipeline.
struct CommandRegistration {
  CommandRegistration(int order, std::function<void(CLI::App&)> setup);
};

void SetupAllCommands(CLI::App& app);

// Checks an option after parsing; throws InputError naming the flag. For use in callbacks.
void RequireExisting(const std::string& path, const std::string& flag);

// `count` comma-separated numbers of a flag's value such as "0.05,1"; throws InputError naming the flag.
std::vector<double> ParseNumbers(const std::string& text, std::size_t count, const std::string& flag);

// Comma-separated whole numbers such as instance ids ("101,203"); throws InputError naming the flag.
std::vector<int> ParseIds(const std::string& text, const std::string& flag);

// An error magnitude given as "METRES,DEGREES" (e.g. --pose-noise 0.05,1), both >= 0.
std::pair<double, double> ParseMetresDegrees(const std::string& text, const std::string& flag);

// CLI11 checks with messages a user can read (CLI11's own ranges print DBL_MAX in full).
// AtLeast(0) on --threads rejects -1 with "--threads: -1 is not >= 0".
CLI::Validator AtLeast(double min);
// "--width: 50 is not in 96..8192".
CLI::Validator InRange(double min, double max);

// Where a command writes. Bad input (not an internal error) when the path cannot be used:
// an output folder must be an existing folder or creatable (no regular file in the way, not
// under a regular file); an output file must not be a folder and its folder must be creatable.
// Returns the problem ("" when fine), e.g. "'/etc/passwd' exists and is not a folder".
std::string OutputPathProblem(const std::filesystem::path& path, bool folder);
// The same as CLI11 checks for --out/--work/--log options (message prefixed by the flag).
CLI::Validator OutputDir();
CLI::Validator OutputFile();
// Throws InputError "FLAG: PROBLEM" unless OutputPathProblem is empty. For use in callbacks.
void RequireOutputPath(const std::filesystem::path& path, bool folder, const std::string& flag);

// Removes `path` when destroyed unless Keep() was called, and only what this run created:
// constructed before the folder is made, it remembers the highest ancestor of `path` that
// does not exist yet and removes that (recursively) on failure; nothing when `path` existed.
class RemoveIfCreatedGuard {
 public:
  explicit RemoveIfCreatedGuard(const std::filesystem::path& path);
  ~RemoveIfCreatedGuard();
  RemoveIfCreatedGuard(const RemoveIfCreatedGuard&) = delete;
  RemoveIfCreatedGuard& operator=(const RemoveIfCreatedGuard&) = delete;
  void Keep() { created_.clear(); }

 private:
  std::filesystem::path created_;  // empty: nothing to remove
};

// An error message made one line: newlines, carriage returns and other control characters
// (e.g. from file bytes quoted back) become escapes such as "\n", "\r", "\x1b".
std::string OneLine(std::string_view message);

}  // namespace mavis

#define MAVIS_COMMAND_CAT2(a, b) a##b
#define MAVIS_COMMAND_CAT(a, b) MAVIS_COMMAND_CAT2(a, b)
#define MAVIS_COMMAND(order, setup) \
  static ::mavis::CommandRegistration MAVIS_COMMAND_CAT(mavis_command_, __LINE__)(order, setup)
