// Pipeline commands: demo, run, status, and stage-run (one stage, as a cluster job runs it).
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <iostream>

#include <fmt/format.h>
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
  SlurmOptions slurm;
};

void AddRunOptions(CLI::App* cmd, RunArgs& args, const std::string& default_work) {
  args.work = default_work;
  cmd->add_option("--work", args.work, "Work folder: cached stage outputs, run.json, report")->capture_default_str();
  cmd->add_option("--executor", args.executor, "Where stages run: local or slurm")
      ->check(CLI::IsMember({"local", "slurm"}))
      ->capture_default_str();
  cmd->add_option("--force", args.force, "Redo a stage (id like splat/3, or a type like splat) although cached");
  cmd->add_option("--parallel-stages", args.parallel_stages, "Stages at once on the local executor (0 = cores)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--slurm-partition", args.slurm.partition, "Slurm partition (default: the cluster's)");
  cmd->add_option("--slurm-cpus", args.slurm.cpus_per_task, "CPUs per Slurm stage job")->capture_default_str();
  cmd->add_option("--slurm-time", args.slurm.time_limit, "Time limit per Slurm stage job")->capture_default_str();
}

void RunConfig(const nlohmann::json& config, const fs::path& config_dir, const RunArgs& args) {
  RunOptions options;
  options.work = fs::absolute(args.work);
  options.force = {args.force.begin(), args.force.end()};
  options.mavis_binary = SelfPath();
  RegisterBuiltinStages();
  WorkLock lock(options.work);
  if (RemoveStaleStaging(options.work) > 0) spdlog::info("resuming after an interrupted run");
  std::unique_ptr<Executor> executor = args.executor == "slurm" ? MakeSlurmExecutor(options.work, args.slurm)
                                                                : MakeLocalExecutor(args.parallel_stages);
  const BatchResult result = RunBatch(config, config_dir, options, *executor);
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
    auto* cmd = app.add_subcommand("status", "Show each stage of a work folder: cached, stale or missing, with key metrics");
    auto work = std::make_shared<std::string>();
    cmd->add_option("--work", *work, "Work folder of a run")->required();
    cmd->callback([work] {
      RequireExisting(*work, "--work");
      RegisterBuiltinStages();
      const auto rows = WorkStatus(*work);
      std::printf("%-24s %-12s %-8s %8s  %s\n", "stage", "key", "state", "seconds", "metrics");
      for (const auto& row : rows) {
        const char* state = row.state == StageState::kCached ? "cached" : row.state == StageState::kStale ? "stale" : "missing";
        const double seconds = row.manifest.is_null() ? 0.0 : row.manifest["timings"].value("seconds", 0.0);
        std::printf("%-24s %-12s %-8s %8.1f  %s\n", row.id.c_str(), row.key.substr(0, 12).c_str(), state, seconds,
                    MetricsSummary(row.manifest).c_str());
      }
    });
  }
  {
    auto* cmd = app.add_subcommand("stage-run", "Run one recorded stage of a work folder (what a cluster job executes)");
    auto work = std::make_shared<std::string>();
    auto stage = std::make_shared<std::string>();
    auto force = std::make_shared<bool>(false);
    cmd->add_option("--work", *work, "Work folder of the run")->required();
    cmd->add_option("--stage", *stage, "Stage id as recorded in run.json")->required();
    cmd->add_flag("--force", *force, "Redo it although cached");
    cmd->callback([work, stage, force] {
      RequireExisting(*work, "--work");
      RegisterBuiltinStages();
      RunRecordedStage(*work, *stage, *force);
    });
  }
}

MAVIS_COMMAND(90, Setup);

}  // namespace
}  // namespace mavis
