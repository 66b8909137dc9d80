// Runs stage jobs as Slurm batch jobs (sbatch with afterok dependencies) and follows them to the end.
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <string>

#include "pipeline/engine.h"

namespace mavis {

struct SlurmOptions {
  std::string partition;        // empty: the cluster's default
  int cpus_per_task = 2;        // --cpus-per-task of a stage job whose type has no entry below
  // --cpus-per-task by stage type: training and refinement use every core they get, triage and
  // the report hardly two. A request above the partition's largest node is lowered to it.
  std::map<std::string, int> cpus_by_type = {{"splat", 8}, {"refine", 4}, {"fly", 4}};
  std::string memory;           // --mem of every job ("16G"); empty: the cluster's default
  std::string time_limit = "04:00:00";
  double poll_seconds = 10.0;   // how often the jobs' states are asked while waiting
  // How long slurmctld may stay unreachable while jobs are unfinished before the run fails.
  double controller_timeout_seconds = 120.0;
  // Submit although WORK is on a node-local file system and the partition has several nodes.
  bool allow_local_work = false;
  int log_tail_lines = 15;      // lines of a failed job's log shown in the error
  void Check() const;
};

// Scripts and logs go to WORK/.slurm/ (<stage>.sh, <stage>.<jobid>.out); `sbatch`, `squeue`,
// `scontrol` and `scancel` must be on PATH (`sacct` is used when the controller has forgotten
// a job). Job states come from the controller, not from a job's absence from the queue: a job
// that ends FAILED, CANCELLED, TIMEOUT, OUT_OF_MEMORY or NODE_FAIL is reported with its exit
// code and the tail of its log, its dependents are cancelled by Slurm, and Execute throws
// StageJobError once every job has ended. SIGINT and SIGTERM while waiting cancel the batch's
// jobs (scancel) before Execute throws. A controller that stays unreachable is an error naming
// the jobs that may still be queued, never "all done".
std::unique_ptr<Executor> MakeSlurmExecutor(const std::filesystem::path& work, const SlurmOptions& options);

}  // namespace mavis
