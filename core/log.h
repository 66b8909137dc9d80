// Logging set-up (spdlog) and a progress reporter for long work.
#pragma once

#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>

#include <spdlog/spdlog.h>

namespace mavis {

struct LogOptions {
  int verbosity = 0;     // -1 quiet (warnings and errors), 0 info, 1 debug, 2 trace
  std::string log_file;  // also log everything at debug level to this file when set
};

void InitLogging(const LogOptions& options);
bool ProgressEnabled();  // false under --quiet

// Shows items done, rate and ETA: a redrawn bar on a terminal, a plain line every few
// seconds otherwise. Thread-safe; Add() is cheap enough to call per item.
class Progress {
 public:
  Progress(std::string label, std::int64_t total);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  void Add(std::int64_t n = 1);
  // Extra text after the counters, e.g. "loss 0.031 psnr 27.4".
  void SetStatus(std::string status);
  void Finish();

 private:
  void Draw(bool final);

  std::string label_;
  std::int64_t total_;
  std::int64_t done_ = 0;
  std::string status_;
  bool tty_;
  bool finished_ = false;
  std::chrono::steady_clock::time_point start_, last_draw_;
  std::mutex mutex_;
};

}  // namespace mavis
