// The stage engine: runs a graph of stages with a content-addressed cache under WORK/.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "pipeline/stage.h"

namespace mavis {

// Runs jobs in dependency order. A job carries both an in-process entry point and the
// command line that does the same in another process (for cluster executors).
class Executor {
 public:
  struct Job {
    std::string id;
    std::vector<std::string> after;  // ids of jobs that must succeed first
    std::function<void()> run;
    std::vector<std::string> command;
    std::string type;  // the stage type, for executors that size resources by it
  };
  virtual ~Executor() = default;
  // Runs every job whose dependencies succeed; then rethrows the first failure, if any.
  virtual void Execute(const std::vector<Job>& jobs) = 0;
};

// Threads on this machine; `parallel_stages` = 0 means one per core.
std::unique_ptr<Executor> MakeLocalExecutor(int parallel_stages = 0);

struct RunOptions {
  std::filesystem::path work;
  std::set<std::string> force;  // stage ids or types to redo although cached
  std::string mavis_binary;     // for executors that start `mavis stage-run` elsewhere
  // Reuse a result of the same inputs although other code made it (see ComputeKeys), instead
  // of redoing the stages whose code changed.
  bool ignore_code_changes = false;
};

// How closely a cached result is checked: the size of every output the manifest lists
// (cheap: catches truncation and deletion), or also its SHA-256.
enum class Verify { kSize, kContent };

// Why the result in `dir` cannot be used ("" when it can): no manifest, a manifest that does
// not parse or is of another format version, an output missing or differing from the record.
// Fills `manifest` when the result is usable.
std::string CheckStageResult(const std::filesystem::path& dir, Verify level, nlohmann::json* manifest = nullptr);

struct StageOutcome {
  std::string id;
  std::string key;
  bool cached = false;
  std::filesystem::path dir;  // WORK/<id>/<key>
  nlohmann::json manifest;
};

// Holds WORK/.lock (flock) for the lifetime of a run; a second run on the same folder gets
// an InputError naming the holder. The kernel releases it when a run dies, even by SIGKILL.
// When the run ends the lock file is removed, and so is WORK if this lock made it and it is
// still empty (a run rejected before any work leaves nothing).
class WorkLock {
 public:
  explicit WorkLock(const std::filesystem::path& work);
  ~WorkLock();
  WorkLock(const WorkLock&) = delete;
  WorkLock& operator=(const WorkLock&) = delete;

 private:
  std::filesystem::path path_;
  bool created_work_ = false;
  int fd_ = -1;
};

// Runs every stage without a usable result (the caller holds the WorkLock), records the graph in
// WORK/run.json and returns the outcomes in dependency order. A result whose outputs fail the
// size check is redone, as is a cached input of a stage that runs whose content no longer
// matches its manifest (checked before that stage starts); both with a warning.
std::vector<StageOutcome> RunStages(const std::vector<StageSpec>& specs, const RunOptions& options,
                                    Executor& executor);

// Runs one stage with its dependencies already complete: the body of every job, in this
// process or in a `mavis stage-run` elsewhere. Skips it when cached unless `force`; throws
// InputError when a dependency's result is missing or damaged.
void ExecuteStage(const std::filesystem::path& work, const StageSpec& spec, const std::string& key,
                  const std::string& input_key, const std::map<std::string, std::string>& dep_keys, bool force);

// Runs the stage `id` recorded in WORK/run.json (its dependencies must be complete).
void RunRecordedStage(const std::filesystem::path& work, const std::string& id, bool force,
                      bool ignore_code_changes = false);

std::filesystem::path StageDir(const std::filesystem::path& work, const std::string& id, const std::string& key);

// Removes staging folders left by runs that were killed (call under the WorkLock).
int RemoveStaleStaging(const std::filesystem::path& work);

// kDamaged: a result for today's key exists but fails CheckStageResult (a run redoes it).
enum class StageState { kCached, kStale, kDamaged, kMissing };
struct StageStatus {
  std::string id;
  std::string key;  // the key the inputs and code give today
  StageState state = StageState::kMissing;
  // Stale: "inputs changed", "code changed" or "an input's code changed"; damaged: what failed.
  std::string reason;
  nlohmann::json manifest;  // of the cached (or, when stale, the newest) result
};
// The state of every stage recorded in WORK/run.json, with inputs re-hashed and results
// checked at `level`.
std::vector<StageStatus> WorkStatus(const std::filesystem::path& work, Verify level = Verify::kSize);

}  // namespace mavis
