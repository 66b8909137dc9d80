// The `mavis` command line: global flags, subcommand dispatch and the error-to-exit-code contract.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string_view>

#include <unistd.h>

#include <CLI/CLI.hpp>
#include <opencv2/core/utils/logger.hpp>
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

namespace {
// The number a check is given, or nullopt when `text` is not one (CLI11 says why later).
std::optional<double> AsNumber(const std::string& text) {
  try {
    std::size_t used = 0;
    const double v = std::stod(text, &used);
    if (used == text.size()) return v;
  } catch (const std::exception&) {
  }
  return std::nullopt;
}
}  // namespace

CLI::Validator AtLeast(double min) {
  return CLI::Validator(
      [min](std::string& input) -> std::string {
        const std::optional<double> v = AsNumber(input);
        if (!v) return fmt::format("'{}' is not a number", input);
        if (!(*v >= min)) return fmt::format("{} is not >= {}", input, min);
        return {};
      },
      fmt::format(">= {}", min));
}

CLI::Validator InRange(double min, double max) {
  return CLI::Validator(
      [min, max](std::string& input) -> std::string {
        const std::optional<double> v = AsNumber(input);
        if (!v) return fmt::format("'{}' is not a number", input);
        if (!(*v >= min && *v <= max)) return fmt::format("{} is not in {}..{}", input, min, max);
        return {};
      },
      fmt::format("{}..{}", min, max));
}

std::string OutputPathProblem(const std::filesystem::path& path, bool folder) {
  namespace fs = std::filesystem;
  if (path.empty()) return "empty path";
  std::error_code ec;
  fs::path p = fs::absolute(path, ec).lexically_normal();
  if (ec) return fmt::format("'{}': {}", path.string(), ec.message());
  if (!p.has_filename()) p = p.parent_path();  // "dir/" names dir
  const fs::file_status status = fs::status(p, ec);
  if (fs::exists(status)) {
    if (folder && !fs::is_directory(status)) return fmt::format("'{}' exists and is not a folder", path.string());
    if (!folder && fs::is_directory(status)) return fmt::format("'{}' is a folder, expected a file name", path.string());
    return {};
  }
  // Not there yet: the nearest existing ancestor must be a folder we may write into.
  fs::path ancestor = p;
  do {
    ancestor = ancestor.parent_path();
  } while (!fs::exists(fs::status(ancestor, ec)) && ancestor != ancestor.root_path() && !ancestor.empty());
  if (!fs::is_directory(fs::status(ancestor, ec)))
    return fmt::format("'{}' cannot be created: '{}' is not a folder", path.string(), ancestor.string());
  if (::access(ancestor.c_str(), W_OK | X_OK) != 0)
    return fmt::format("'{}' cannot be created: no write permission in '{}'", path.string(), ancestor.string());
  return {};
}

CLI::Validator OutputDir() {
  return CLI::Validator([](std::string& input) { return OutputPathProblem(input, true); }, "DIR");
}

CLI::Validator OutputFile() {
  return CLI::Validator([](std::string& input) { return OutputPathProblem(input, false); }, "FILE");
}

void RequireOutputPath(const std::filesystem::path& path, bool folder, const std::string& flag) {
  const std::string problem = OutputPathProblem(path, folder);
  MAVIS_CHECK_INPUT(problem.empty(), "{}: {}", flag, problem);
}

RemoveIfCreatedGuard::RemoveIfCreatedGuard(const std::filesystem::path& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::path p = fs::absolute(path, ec).lexically_normal();
  if (ec || p.empty()) return;
  if (!p.has_filename()) p = p.parent_path();
  // The highest ancestor that does not exist yet is what create_directories(path) makes first.
  while (!fs::exists(fs::symlink_status(p, ec))) {
    created_ = p;
    if (p == p.parent_path()) break;
    p = p.parent_path();
  }
}

RemoveIfCreatedGuard::~RemoveIfCreatedGuard() {
  if (created_.empty()) return;
  std::error_code ec;
  std::filesystem::remove_all(created_, ec);
}

std::string OneLine(std::string_view message) {
  // A message ending in a newline of its own is not a second line.
  while (!message.empty() && (message.back() == '\n' || message.back() == '\r')) message.remove_suffix(1);
  std::string out;
  out.reserve(message.size());
  for (const char c : message) {
    const auto u = static_cast<unsigned char>(c);
    if (c == '\n') out += "\\n";
    else if (c == '\r') out += "\\r";
    else if (c == '\t') out += "\\t";
    else if (u < 0x20 || u == 0x7f) out += fmt::format("\\x{:02x}", u);
    else out += c;
  }
  return out;
}

}  // namespace mavis

namespace {
// The subcommands the parse got to, outermost first (the root app first).
std::vector<const CLI::App*> ParsedChain(const CLI::App& app) {
  std::vector<const CLI::App*> chain = {&app};
  for (std::vector<CLI::App*> subs = app.get_subcommands(); !subs.empty(); subs = chain.back()->get_subcommands())
    chain.push_back(subs.front());
  return chain;
}

std::string CommandName(const std::vector<const CLI::App*>& chain, std::size_t depth) {
  std::string name = "mavis";
  for (std::size_t i = 1; i <= depth; ++i) name += " " + chain[i]->get_name();
  return name;
}

// A CLI11 error as one line that says where to look: "--threads: -1 is not >= 0 (see mavis
// --help)", pointing at the command that owns the option the message starts with, else the
// deepest one parsed. "A subcommand is required" with a word left over says it is unknown.
std::string ParseErrorMessage(const CLI::App& app, const CLI::ParseError& e) {
  const std::vector<const CLI::App*> chain = ParsedChain(app);
  std::size_t depth = chain.size() - 1;
  std::string message = e.what();
  const std::vector<std::string> left = chain.back()->remaining();
  if (chain.back()->get_require_subcommand_min() > 0 && chain.back()->get_subcommands().empty() && !left.empty() &&
      !left.front().empty() && left.front()[0] != '-') {
    message = fmt::format("unknown command '{}'", CommandName(chain, depth) + " " + left.front());
  }
  // The first option named in the message: "--threads: ..." or "Could not convert: --threads = 1e12".
  std::string flag;
  if (const std::size_t at = message.rfind("--", 0) == 0 ? 0 : message.find(" --"); at != std::string::npos) {
    const std::size_t begin = message[at] == ' ' ? at + 1 : at;
    flag = message.substr(begin, message.find_first_of(":= ,", begin) - begin);
  }
  if (flag.size() > 2) {
    for (std::size_t d = chain.size(); d-- > 0;) {
      if (chain[d]->get_option_no_throw(flag) != nullptr) {
        depth = d;
        break;
      }
    }
  }
  return fmt::format("{} (see {} --help)", message, CommandName(chain, depth));
}

void PrintError(const char* kind, std::string_view message) {
  std::fprintf(stderr, "mavis: %s: %s\n", kind, mavis::OneLine(message).c_str());
}
}  // namespace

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
  app.add_option("--threads", threads, "Worker threads (0 = all cores)")->check(mavis::AtLeast(0));
  app.add_option("--log", log_file, "Also write a debug-level log to this file")->check(mavis::OutputFile());
  app.parse_complete_callback([&] {
    mavis::InitLogging({quiet ? -1 : verbosity, log_file});
    // OpenCV's own log lines ("[ WARN:0@...] imread_...") only with -v: errors reach the user
    // as mavis's one line.
    cv::utils::logging::setLogLevel(verbosity >= 1 && !quiet ? cv::utils::logging::LOG_LEVEL_WARNING
                                                             : cv::utils::logging::LOG_LEVEL_SILENT);
    mavis::SetNumThreads(threads);
  });
  mavis::SetupAllCommands(app);

  try {
    app.parse(argc, argv);
  } catch (const CLI::Success& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    // One line instead of CLI11's message plus "Run with --help for more information.".
    PrintError("error", ParseErrorMessage(app, e));
    return 2;
  } catch (const mavis::InputError& e) {
    PrintError("error", e.what());
    return 2;
  } catch (const mavis::ExternalError& e) {
    PrintError("error", e.what());
    return 1;
  } catch (const std::exception& e) {
    PrintError("internal error", e.what());
    return 1;
  }
  return 0;
}
