// How a `mavis` subcommand plugs in: a file in apps/ registers itself with MAVIS_COMMAND.
#pragma once

#include <functional>
#include <string>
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

}  // namespace mavis

#define MAVIS_COMMAND_CAT2(a, b) a##b
#define MAVIS_COMMAND_CAT(a, b) MAVIS_COMMAND_CAT2(a, b)
#define MAVIS_COMMAND(order, setup) \
  static ::mavis::CommandRegistration MAVIS_COMMAND_CAT(mavis_command_, __LINE__)(order, setup)
