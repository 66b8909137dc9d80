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
};

struct StageOutcome {
  std::string id;
  std::string key;
  bool cached = false;
  std::filesystem::path dir;  // WORK/<id>/<key>
  nlohmann::json manifest;
};

// Holds WORK/.lock (flock) for the lifetime of a run; a second run on the same folder gets
// an InputError naming the holder. The kernel releases it when a run dies, even by SIGKILL.
class WorkLock {
 public:
  explicit WorkLock(const std::filesystem::path& work);
  ~WorkLock();
  WorkLock(const WorkLock&) = delete;
  WorkLock& operator=(const WorkLock&) = delete;

 private:
  int fd_ = -1;
};

// Runs every stage that is not cached (the caller holds the WorkLock), records the graph in
// WORK/run.json and returns the outcomes in dependency order.
std::vector<StageOutcome> RunStages(const std::vector<StageSpec>& specs, const RunOptions& options,
                                    Executor& executor);

// Runs one stage with its dependencies already complete: the body of every job, in this
// process or in a `mavis stage-run` elsewhere. Skips it when cached unless `force`.
void ExecuteStage(const std::filesystem::path& work, const StageSpec& spec, const std::string& key,
                  const std::map<std::string, std::string>& dep_keys, bool force);

// Runs the stage `id` recorded in WORK/run.json (its dependencies must be complete).
void RunRecordedStage(const std::filesystem::path& work, const std::string& id, bool force);

std::filesystem::path StageDir(const std::filesystem::path& work, const std::string& id, const std::string& key);

// Removes staging folders left by runs that were killed (call under the WorkLock).
int RemoveStaleStaging(const std::filesystem::path& work);

enum class StageState { kCached, kStale, kMissing };
struct StageStatus {
  std::string id;
  std::string key;  // the key the inputs give today
  StageState state = StageState::kMissing;
  nlohmann::json manifest;  // of the cached (or, when stale, the last) output
};
// The state of every stage recorded in WORK/run.json, with inputs re-hashed.
std::vector<StageStatus> WorkStatus(const std::filesystem::path& work);

}  // namespace mavis
