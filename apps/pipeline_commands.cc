// Pipeline commands: demo, run, status, and stage-run (one stage, as a cluster job runs it).
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <iostream>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include "apps/command.h"
#include "core/error.h"
#include "pipeline/batch.h"
#include "pipeline/config.h"
#include "pipeline/engine.h"
#include "pipeline/slurm.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

std::string SelfPath() {
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("mavis") : self.string();
}

struct RunArgs {
  std::string config;
  std::string work;
  std::string executor = "local";
  std::vector<std::string> force;
  int parallel_stages = 0;
  bool ignore_code_changes = false;
  SlurmOptions slurm;
  std::vector<std::string> slurm_stage_cpus;  // parsed into slurm.cpus_by_type
};

void AddRunOptions(CLI::App* cmd, RunArgs& args, const std::string& default_work) {
  args.work = default_work;
  cmd->add_option("--work", args.work, "Work folder: cached stage outputs, run.json, report")
      ->capture_default_str()
      ->check(OutputDir());
  cmd->add_option("--executor", args.executor, "Where stages run: local or slurm")
      ->check(CLI::IsMember({"local", "slurm"}))
      ->capture_default_str();
  cmd->add_option("--force", args.force, "Redo a stage (id like splat/3, or a type like splat) although cached");
  cmd->add_flag("--ignore-code-changes", args.ignore_code_changes,
                "Reuse results of the same inputs made by an older build instead of redoing the stages whose code changed");
  cmd->add_option("--parallel-stages", args.parallel_stages, "Stages at once on the local executor (0 = cores)")
      ->check(AtLeast(0));
  cmd->add_option("--slurm-partition", args.slurm.partition, "Slurm partition (default: the cluster's)");
  cmd->add_option("--slurm-cpus", args.slurm.cpus_per_task, "CPUs per Slurm stage job")->capture_default_str();
  cmd->add_option("--slurm-time", args.slurm.time_limit, "Time limit per Slurm stage job")->capture_default_str();
  cmd->add_option("--slurm-mem", args.slurm.memory, "Memory per Slurm stage job, e.g. 16G (default: the cluster's)");
  cmd->add_option("--slurm-stage-cpus", args.slurm_stage_cpus,
                  "CPUs by stage type, e.g. splat=16,triage=1 (default splat=8,refine=4,fly=4; other types "
                  "--slurm-cpus; capped at the largest node)")
      ->delimiter(',')
      ->each([&args](const std::string& entry) {
        const std::size_t eq = entry.find('=');
        int cpus = 0;
        const bool number = eq != std::string::npos && eq + 1 < entry.size() &&
                            entry.find_first_not_of("0123456789", eq + 1) == std::string::npos &&
                            (cpus = std::atoi(entry.c_str() + eq + 1)) > 0;
        if (eq == 0 || !number) throw CLI::ValidationError("'" + entry + "' is not TYPE=CPUS");
        args.slurm.cpus_by_type[entry.substr(0, eq)] = cpus;
      });
  cmd->add_option("--slurm-poll", args.slurm.poll_seconds, "Seconds between job-state queries")->capture_default_str();
  cmd->add_flag("--slurm-allow-local-work", args.slurm.allow_local_work,
                "Submit although --work is on a node-local file system of a multi-node partition");
}

void RunConfig(const nlohmann::json& config, const fs::path& config_dir, const RunArgs& args) {
  RequireOutputPath(args.work, true, "--work");  // also the default, which CLI11 does not check
  RunOptions options;
  options.work = fs::absolute(args.work);
  options.force = {args.force.begin(), args.force.end()};
  options.mavis_binary = SelfPath();
  options.ignore_code_changes = args.ignore_code_changes;
  RegisterBuiltinStages();
  const std::vector<std::string> known = StageTypeNames();
  for (const auto& [type, cpus] : args.slurm.cpus_by_type) {
    MAVIS_CHECK_INPUT(std::find(known.begin(), known.end(), type) != known.end(),
                      "--slurm-stage-cpus: '{}' is not a stage type ({})", type, fmt::join(known, ", "));
  }
  // A config rejected here leaves nothing behind, not even the work folder and its lock.
  const CheckedBatch batch = CheckBatch(config, config_dir);
  WorkLock lock(options.work);
  if (RemoveStaleStaging(options.work) > 0) spdlog::info("resuming after an interrupted run");
  std::unique_ptr<Executor> executor = args.executor == "slurm" ? MakeSlurmExecutor(options.work, args.slurm)
                                                                : MakeLocalExecutor(args.parallel_stages);
  const BatchResult result = RunBatch(batch, options, *executor);
  int cached = 0;
  for (const auto& s : result.stages) cached += s.cached;
  std::printf("%zu stages (%d cached, %zu run); report: %s\n", result.stages.size(), cached,
              result.stages.size() - cached, result.report.string().c_str());
}

// Up to four scalar metrics, the ones users look for first (PSNR, kept frames, ...) leading.
std::string MetricsSummary(const nlohmann::json& manifest) {
  std::string out;
  if (!manifest.contains("metrics")) return out;
  const nlohmann::json& metrics = manifest["metrics"];
  std::vector<std::string> names = {"psnr", "psnr_masked", "ssim", "gaussians", "kept", "dropped", "frames", "map_points"};
  for (const auto& [name, value] : metrics.items()) {
    if (std::find(names.begin(), names.end(), name) == names.end()) names.push_back(name);
  }
  int shown = 0;
  for (const auto& name : names) {
    if (!metrics.contains(name)) continue;
    const nlohmann::json& value = metrics[name];
    if (!value.is_number()) continue;
    if (shown++ == 4) break;
    out += (out.empty() ? "" : " ") + name + "=" +
           (value.is_number_float() ? fmt::format("{:.4g}", value.get<double>()) : value.dump());
  }
  return out;
}

void Setup(CLI::App& app) {
  {
    auto* cmd = app.add_subcommand("demo", "Run the whole pipeline on the embedded default site and print the report path");
    auto args = std::make_shared<RunArgs>();
    AddRunOptions(cmd, *args, "work/demo");
    cmd->callback([args] { RunConfig(DemoConfig(), fs::current_path(), *args); });
  }
  {
    auto* cmd = app.add_subcommand("run", "Run a batch described by a YAML or JSON config (cached stages are skipped)");
    auto args = std::make_shared<RunArgs>();
    cmd->add_option("config", args->config, "Batch config (YAML or JSON)")->required();
    AddRunOptions(cmd, *args, "work");
    cmd->callback([args] {
      RequireExisting(args->config, "CONFIG");
      RunConfig(ReadConfigFile(args->config), fs::absolute(args->config).parent_path(), *args);
    });
  }
  {
    auto* cmd = app.add_subcommand("status", "Show each stage of a work folder: cached, stale, damaged or missing, with key metrics");
    auto work = std::make_shared<std::string>();
    auto verify = std::make_shared<bool>(false);
    cmd->add_option("--work", *work, "Work folder of a run")->required();
    cmd->add_flag("--verify", *verify, "Check every cached output against its recorded SHA-256 (default: its size)");
    cmd->callback([work, verify] {
      RequireExisting(*work, "--work");
      RegisterBuiltinStages();
      const auto rows = WorkStatus(*work, *verify ? Verify::kContent : Verify::kSize);
      std::printf("%-24s %-12s %-32s %8s  %s\n", "stage", "key", "state", "seconds", "metrics");
      for (const auto& row : rows) {
        std::string state = row.state == StageState::kCached  ? "cached"
                            : row.state == StageState::kStale ? "stale"
                            : row.state == StageState::kDamaged ? "damaged"
                                                                : "missing";
        if (row.state == StageState::kStale) state += " (" + row.reason + ")";
        const double seconds = row.manifest.is_null() ? 0.0 : row.manifest["timings"].value("seconds", 0.0);
        const std::string detail = row.state == StageState::kDamaged ? row.reason + "; a run redoes it"
                                                                     : MetricsSummary(row.manifest);
        std::printf("%-24s %-12s %-32s %8.1f  %s\n", row.id.c_str(), row.key.substr(0, 12).c_str(), state.c_str(),
                    seconds, detail.c_str());
      }
    });
  }
  {
    auto* cmd = app.add_subcommand("stage-run", "Run one recorded stage of a work folder (what a cluster job executes)");
    auto work = std::make_shared<std::string>();
    auto stage = std::make_shared<std::string>();
    auto force = std::make_shared<bool>(false);
    auto ignore_code_changes = std::make_shared<bool>(false);
    cmd->add_option("--work", *work, "Work folder of the run")->required();
    cmd->add_option("--stage", *stage, "Stage id as recorded in run.json")->required();
    cmd->add_flag("--force", *force, "Redo it although cached");
    cmd->add_flag("--ignore-code-changes", *ignore_code_changes, "Inputs made by older builds count as cached");
    cmd->callback([work, stage, force, ignore_code_changes] {
      RequireExisting(*work, "--work");
      RegisterBuiltinStages();
      RunRecordedStage(*work, *stage, *force, *ignore_code_changes);
    });
  }
}

MAVIS_COMMAND(90, Setup);

}  // namespace
}  // namespace mavis
