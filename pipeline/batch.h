// A batch: the stage graph a config describes, run phase by phase through the engine.
// site → survey → segment, then either plan → fly → triage → refine → splat per instance
// (`fly`), or per instance capture (scripted orbit) → triage → refine → splat, or, for a
// post-flight batch (`log`), triage → refine → splat per instance; then report.
#pragma once

#include <filesystem>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "pipeline/engine.h"

namespace mavis {

// The embedded default batch of `mavis demo`: the `small` site, one column.
nlohmann::json DemoConfig();

// Fills defaults and checks keys and values; throws InputError naming the bad key.
// `config_dir` resolves relative paths in the config.
nlohmann::json NormalizeBatchConfig(const nlohmann::json& config, const std::filesystem::path& config_dir);

// Parses every stage's options of a normalized config (unknown keys, values out of range);
// throws InputError naming the key.
void CheckBatchOptions(const nlohmann::json& config);

// A batch config that passed CheckBatch, the only way to make one: RunBatch takes nothing else,
// so a config is checked once, and before the caller takes the work folder's lock.
class CheckedBatch {
 public:
  // Normalized: every top-level key present, paths absolute.
  const nlohmann::json& config() const { return config_; }
  // The config names `fly` (the autonomous flight); the normalized one has it either way.
  bool fly() const { return fly_; }

 private:
  friend CheckedBatch CheckBatch(const nlohmann::json& config, const std::filesystem::path& config_dir);
  CheckedBatch(nlohmann::json config, bool fly) : config_(std::move(config)), fly_(fly) {}
  nlohmann::json config_;
  bool fly_;
};
// NormalizeBatchConfig, then CheckBatchOptions: a typo stops the batch before any work.
CheckedBatch CheckBatch(const nlohmann::json& config, const std::filesystem::path& config_dir);

struct BatchResult {
  std::vector<StageOutcome> stages;
  std::filesystem::path report;  // report/index.html of the report stage
};

// Registers the stage types of every module (idempotent).
void RegisterBuiltinStages();

BatchResult RunBatch(const CheckedBatch& batch, const RunOptions& options, Executor& executor);

}  // namespace mavis
