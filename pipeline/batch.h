// A batch: the stage graph a config describes, run phase by phase through the engine.
// site → survey → segment, then either plan → fly → triage → refine → splat per instance
// (`fly`), or per instance capture (scripted orbit) → triage → refine → splat, or, for a
// post-flight batch (`log`), triage → refine → splat per instance; then report.
#pragma once

#include <filesystem>
#include <vector>

#include <nlohmann/json.hpp>

#include "pipeline/engine.h"

namespace mavis {

// The embedded default batch of `mavis demo`: the `small` site, one column.
nlohmann::json DemoConfig();

// Fills defaults and checks keys and values; throws InputError naming the bad key.
// `config_dir` resolves relative paths in the config.
nlohmann::json NormalizeBatchConfig(const nlohmann::json& config, const std::filesystem::path& config_dir);

struct BatchResult {
  std::vector<StageOutcome> stages;
  std::filesystem::path report;  // report/index.html of the report stage
};

// Parses every stage's options of a normalized config (unknown keys, values out of range),
// so a typo stops the batch before any work; throws InputError naming the key.
void CheckBatchOptions(const nlohmann::json& config);

// Registers the stage types of every module (idempotent).
void RegisterBuiltinStages();

BatchResult RunBatch(const nlohmann::json& config, const std::filesystem::path& config_dir,
                     const RunOptions& options, Executor& executor);

}  // namespace mavis
