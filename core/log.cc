#include "core/log.h"

#include <unistd.h>

#include <cstdio>
#include <vector>

#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>

#include "core/error.h"

namespace mavis {
namespace {
bool g_progress = true;
}

void InitLogging(const LogOptions& options) {
  std::vector<spdlog::sink_ptr> sinks;
  auto console = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
  spdlog::level::level_enum level = spdlog::level::info;
  if (options.verbosity < 0) level = spdlog::level::warn;
  if (options.verbosity == 1) level = spdlog::level::debug;
  if (options.verbosity >= 2) level = spdlog::level::trace;
  console->set_level(level);
  console->set_pattern("%^[%H:%M:%S %l]%$ %v");
  sinks.push_back(console);
  spdlog::level::level_enum logger_level = level;
  if (!options.log_file.empty()) {
    std::shared_ptr<spdlog::sinks::basic_file_sink_mt> file;
    try {
      file = std::make_shared<spdlog::sinks::basic_file_sink_mt>(options.log_file);
    } catch (const spdlog::spdlog_ex& e) {
      // A log file we cannot open is the user's path, not our failure.
      ThrowInput("log file '{}' cannot be written: {}", options.log_file, e.what());
    }
    file->set_level(spdlog::level::debug);
    file->set_pattern("[%Y-%m-%d %H:%M:%S.%e %l %t] %v");
    sinks.push_back(file);
    logger_level = std::min(level, spdlog::level::debug);
  }
  auto logger = std::make_shared<spdlog::logger>("mavis", sinks.begin(), sinks.end());
  logger->set_level(logger_level);
  logger->flush_on(spdlog::level::info);
  spdlog::set_default_logger(logger);
  g_progress = options.verbosity >= 0;
}

bool ProgressEnabled() { return g_progress; }

Progress::Progress(std::string label, std::int64_t total)
    : label_(std::move(label)), total_(total), tty_(isatty(STDERR_FILENO) == 1),
      start_(std::chrono::steady_clock::now()), last_draw_(start_) {}

Progress::~Progress() { Finish(); }

void Progress::Add(std::int64_t n) {
  std::lock_guard lock(mutex_);
  done_ += n;
  const auto now = std::chrono::steady_clock::now();
  const auto period = tty_ ? std::chrono::milliseconds(200) : std::chrono::milliseconds(5000);
  if (now - last_draw_ >= period) {
    last_draw_ = now;
    Draw(false);
  }
}

void Progress::SetStatus(std::string status) {
  std::lock_guard lock(mutex_);
  status_ = std::move(status);
}

void Progress::Finish() {
  std::lock_guard lock(mutex_);
  if (finished_) return;
  finished_ = true;
  Draw(true);
}

void Progress::Draw(bool final) {
  if (!ProgressEnabled()) return;
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double rate = seconds > 0 ? done_ / seconds : 0.0;
  const double eta = rate > 0 && total_ > 0 ? (total_ - done_) / rate : 0.0;
  const double fraction = total_ > 0 ? std::min(1.0, static_cast<double>(done_) / total_) : 0.0;
  std::string line = fmt::format("{} {}/{} ({:.1f}/s, {:.0f}s, ETA {:.0f}s)", label_, done_, total_, rate, seconds,
                                 final ? 0.0 : eta);
  if (!status_.empty()) line += " " + status_;
  if (tty_) {
    constexpr int kWidth = 24;
    const int filled = static_cast<int>(fraction * kWidth);
    std::fprintf(stderr, "\r\033[K[%s%s] %s%s", std::string(filled, '#').c_str(),
                 std::string(kWidth - filled, '.').c_str(), line.c_str(), final ? "\n" : "");
  } else if (!final || done_ > 0) {
    spdlog::info("{}", line);
  }
  std::fflush(stderr);
}

}  // namespace mavis
