// Runs stage jobs as Slurm batch jobs (sbatch with afterok dependencies) and waits for them.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "pipeline/engine.h"

namespace mavis {

struct SlurmOptions {
  std::string partition;        // empty: the cluster's default
  int cpus_per_task = 2;        // --cpus-per-task of every stage job
  std::string time_limit = "04:00:00";
  double poll_seconds = 10.0;   // how often squeue is asked while waiting
  void Check() const;
};

// Scripts and logs go to WORK/.slurm/; `sbatch` and `squeue` must be on PATH.
std::unique_ptr<Executor> MakeSlurmExecutor(const std::filesystem::path& work, const SlurmOptions& options);

}  // namespace mavis
