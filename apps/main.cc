// The `mavis` command line: global flags, subcommand dispatch and the error-to-exit-code contract.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <map>
#include <sstream>
#include <stdexcept>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "apps/command.h"
#include "core/error.h"
#include "core/log.h"
#include "core/parallel.h"

namespace mavis {
namespace {
std::multimap<int, std::function<void(CLI::App&)>>& Registry() {
  static std::multimap<int, std::function<void(CLI::App&)>> registry;
  return registry;
}
}  // namespace

CommandRegistration::CommandRegistration(int order, std::function<void(CLI::App&)> setup) {
  Registry().emplace(order, std::move(setup));
}

void SetupAllCommands(CLI::App& app) {
  for (auto& [order, setup] : Registry()) setup(app);
}

void RequireExisting(const std::string& path, const std::string& flag) {
  MAVIS_CHECK_INPUT(std::filesystem::exists(path), "{}: '{}' does not exist", flag, path);
}

std::vector<double> ParseNumbers(const std::string& text, std::size_t count, const std::string& flag) {
  std::vector<double> values;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      std::size_t used = 0;
      values.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      ThrowInput("{}: '{}' is not a number in '{}'", flag, item, text);
    }
  }
  MAVIS_CHECK_INPUT(values.size() == count, "{}: expected {} comma-separated numbers, got '{}'", flag, count, text);
  return values;
}

std::vector<int> ParseIds(const std::string& text, const std::string& flag) {
  std::vector<int> ids;
  for (double v : ParseNumbers(text, std::count(text.begin(), text.end(), ',') + 1, flag)) {
    MAVIS_CHECK_INPUT(v == std::floor(v) && std::abs(v) < 1e9, "{}: '{}' is not a whole number in '{}'", flag, v, text);
    ids.push_back(static_cast<int>(v));
  }
  return ids;
}

std::pair<double, double> ParseMetresDegrees(const std::string& text, const std::string& flag) {
  const std::vector<double> v = ParseNumbers(text, 2, flag);
  MAVIS_CHECK_INPUT(v[0] >= 0 && v[1] >= 0, "{} must be METRES,DEGREES (two numbers >= 0), got '{}'", flag, text);
  return {v[0], v[1]};
}

}  // namespace mavis

int main(int argc, char** argv) {
  // Anything that escapes as std::terminate still ends with one line and exit code 1.
  std::set_terminate([] {
    std::fputs("mavis: internal error: unexpected termination\n", stderr);
    std::_Exit(1);
  });

  CLI::App app{"mavis: indoor drone inspection flights to per-structure 3D Gaussian Splatting models"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("mavis ") + MAVIS_VERSION);
  int verbosity = 0;
  bool quiet = false;
  int threads = 0;
  std::string log_file;
  app.add_flag("-v,--verbose", verbosity, "More log output (repeat for trace)");
  app.add_flag("--quiet", quiet, "Only warnings and errors, no progress bars");
  app.add_option("--threads", threads, "Worker threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  app.add_option("--log", log_file, "Also write a debug-level log to this file");
  app.parse_complete_callback([&] {
    mavis::InitLogging({quiet ? -1 : verbosity, log_file});
    mavis::SetNumThreads(threads);
  });
  mavis::SetupAllCommands(app);

  try {
    app.parse(argc, argv);
  } catch (const CLI::Success& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);  // prints the usage error
    return 2;
  } catch (const mavis::InputError& e) {
    std::fprintf(stderr, "mavis: error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mavis: internal error: %s\n", e.what());
    return 1;
  }
  return 0;
}
