#include "pipeline/slurm.h"

#include <sys/wait.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <map>
#include <thread>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace fs = std::filesystem;

namespace {

std::string ShellQuote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// Runs a shell command and returns its stdout; throws on a non-zero exit.
std::string Capture(const std::string& command) {
  FILE* pipe = ::popen(command.c_str(), "r");
  MAVIS_CHECK_INPUT(pipe != nullptr, "cannot run '{}'", command);
  std::string out;
  std::array<char, 4096> buf{};
  while (std::size_t n = std::fread(buf.data(), 1, buf.size(), pipe)) out.append(buf.data(), n);
  const int status = ::pclose(pipe);
  MAVIS_CHECK_INPUT(status != -1 && WIFEXITED(status) && WEXITSTATUS(status) == 0, "'{}' failed: {}", command, out);
  return out;
}

class SlurmExecutor : public Executor {
 public:
  SlurmExecutor(fs::path work, SlurmOptions options) : work_(std::move(work)), options_(std::move(options)) {}

  void Execute(const std::vector<Job>& jobs) override {
    const fs::path dir = work_ / ".slurm";
    fs::create_directories(dir);
    std::map<std::string, std::string> slurm_ids;
    for (const auto& job : jobs) {
      std::string name = job.id;
      for (char& c : name) c = (c == '/') ? '_' : c;
      const fs::path script = dir / (name + ".sh");
      std::string text = "#!/bin/bash\n";
      text += fmt::format("#SBATCH --job-name=mavis-{}\n#SBATCH --cpus-per-task={}\n#SBATCH --time={}\n", name,
                          options_.cpus_per_task, options_.time_limit);
      text += fmt::format("#SBATCH --output={}\n", (dir / (name + ".out")).string());
      if (!options_.partition.empty()) text += "#SBATCH --partition=" + options_.partition + "\n";
      // The global --threads goes before the subcommand: the job uses the CPUs it was given.
      text += "set -e\nexec " + ShellQuote(job.command.at(0)) + fmt::format(" --threads {}", options_.cpus_per_task);
      // Appended piecewise: `" " + temporary` trips GCC 12's false -Wrestrict warning.
      for (std::size_t i = 1; i < job.command.size(); ++i) text.append(" ").append(ShellQuote(job.command[i]));
      text += "\n";
      WriteFileAtomic(script, text);
      std::string deps;
      for (const auto& after : job.after) {
        auto it = slurm_ids.find(after);
        if (it != slurm_ids.end()) deps += (deps.empty() ? "" : ":") + it->second;
      }
      std::string command = "sbatch --parsable";
      if (!deps.empty()) command += " --dependency=afterok:" + deps + " --kill-on-invalid-dep=yes";
      command.append(" ").append(ShellQuote(script.string()));
      std::string id = Capture(command);
      id = id.substr(0, id.find_first_of(";\n"));
      MAVIS_CHECK_INPUT(!id.empty(), "sbatch gave no job id for stage {}", job.id);
      slurm_ids[job.id] = id;
      spdlog::info("[{}] submitted as Slurm job {}", job.id, id);
    }
    std::string all;
    for (const auto& [stage, id] : slurm_ids) all += (all.empty() ? "" : ",") + id;
    while (!all.empty()) {
      const std::string queued = Capture("squeue -h -o %i -j " + all + " 2>/dev/null || true");
      if (queued.find_first_not_of(" \n") == std::string::npos) break;
      std::this_thread::sleep_for(std::chrono::duration<double>(options_.poll_seconds));
    }
    // Success is judged by RunStages from the stage outputs, which a failed job never commits.
  }

 private:
  fs::path work_;
  SlurmOptions options_;
};

}  // namespace

void SlurmOptions::Check() const {
  MAVIS_CHECK_INPUT(cpus_per_task > 0, "slurm.cpus_per_task must be positive, got {}", cpus_per_task);
  MAVIS_CHECK_INPUT(poll_seconds > 0, "slurm.poll_seconds must be positive, got {}", poll_seconds);
  MAVIS_CHECK_INPUT(!time_limit.empty(), "slurm.time_limit must not be empty");
}

std::unique_ptr<Executor> MakeSlurmExecutor(const fs::path& work, const SlurmOptions& options) {
  options.Check();
  return std::make_unique<SlurmExecutor>(work, options);
}

}  // namespace mavis
