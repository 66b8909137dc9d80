#include "pipeline/slurm.h"

#include <signal.h>
#include <sys/vfs.h>
#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <deque>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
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

struct CommandResult {
  bool ok = false;
  std::string out;  // stdout and stderr
};

// Runs a shell command; its output with stderr folded in.
CommandResult RunCommand(const std::string& command) {
  CommandResult r;
  FILE* pipe = ::popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return {false, "cannot start a shell"};
  std::array<char, 4096> buf{};
  while (std::size_t n = std::fread(buf.data(), 1, buf.size(), pipe)) r.out.append(buf.data(), n);
  const int status = ::pclose(pipe);
  r.ok = status != -1 && WIFEXITED(status) && WEXITSTATUS(status) == 0;
  return r;
}

std::string FirstLine(const std::string& s) {
  const std::size_t begin = s.find_first_not_of(" \n");
  if (begin == std::string::npos) return "";
  return s.substr(begin, s.find('\n', begin) - begin);
}

// Set by SIGINT / SIGTERM while jobs are followed.
volatile sig_atomic_t g_signal = 0;
void OnSignal(int signal) { g_signal = signal; }

// Installs the handlers for its lifetime and restores the previous ones.
class SignalGuard {
 public:
  SignalGuard() {
    g_signal = 0;
    struct sigaction action {};
    action.sa_handler = OnSignal;
    sigemptyset(&action.sa_mask);
    sigaction(SIGINT, &action, &old_int_);
    sigaction(SIGTERM, &action, &old_term_);
  }
  ~SignalGuard() {
    sigaction(SIGINT, &old_int_, nullptr);
    sigaction(SIGTERM, &old_term_, nullptr);
  }
  SignalGuard(const SignalGuard&) = delete;
  SignalGuard& operator=(const SignalGuard&) = delete;

 private:
  struct sigaction old_int_ {}, old_term_ {};
};

const std::set<std::string>& TerminalStates() {
  static const std::set<std::string> states = {"COMPLETED", "FAILED",    "CANCELLED",     "TIMEOUT",  "OUT_OF_MEMORY",
                                               "NODE_FAIL", "PREEMPTED", "BOOT_FAIL",     "DEADLINE", "REVOKED",
                                               "SPECIAL_EXIT"};
  return states;
}

// File systems a job on another node cannot see (statfs f_type).
std::string LocalFileSystem(const fs::path& path) {
  struct statfs s {};
  if (::statfs(path.c_str(), &s) != 0) return "";
  switch (static_cast<unsigned long>(s.f_type)) {
    case 0xEF53: return "ext4";
    case 0x58465342: return "xfs";
    case 0x9123683E: return "btrfs";
    case 0x01021994: return "tmpfs";
    case 0x794C7630: return "overlayfs";
    case 0x2FC12FC1: return "zfs";
    default: return "";  // NFS, Lustre, GPFS, BeeGFS, CephFS, ... or unknown: assumed shared
  }
}

struct SlurmJob {
  std::string stage;
  std::string type;
  std::string id;
  fs::path log;
  std::string state = "PENDING";
  std::string exit_code;  // "code:signal" as Slurm reports it
  std::string reason;
  bool ended = false;
};

std::string LogTail(const fs::path& log, int lines) {
  std::ifstream in(log);
  if (!in) return "(no log at " + log.string() + ")";
  std::deque<std::string> tail;
  for (std::string line; std::getline(in, line);) {
    tail.push_back(line);
    if (static_cast<int>(tail.size()) > lines) tail.pop_front();
  }
  std::string out;
  for (const std::string& line : tail) out += "    " + line + "\n";
  return out.empty() ? "    (empty log)\n" : out;
}

// The last "error: ..." line of a job's log: what mavis printed when the stage failed.
std::string LogError(const fs::path& log) {
  std::ifstream in(log);
  std::string found;
  for (std::string line; std::getline(in, line);) {
    if (line.find("error: ") != std::string::npos) found = line;
  }
  return found;
}

class SlurmExecutor : public Executor {
 public:
  SlurmExecutor(fs::path work, SlurmOptions options) : work_(std::move(work)), options_(std::move(options)) {}

  void Execute(const std::vector<Job>& jobs) override {
    const fs::path dir = work_ / ".slurm";
    fs::create_directories(dir);
    CheckCluster();
    SignalGuard guard;
    std::vector<SlurmJob> submitted;
    std::map<std::string, std::string> slurm_ids;  // stage -> job id
    try {
      for (const auto& job : jobs) {
        if (g_signal) break;
        SlurmJob s = Submit(job, dir, slurm_ids);
        slurm_ids[job.id] = s.id;
        submitted.push_back(std::move(s));
      }
    } catch (...) {
      Cancel(submitted, "a submission failed");
      throw;
    }
    Follow(submitted);
  }

 private:
  // The partition's nodes: the largest CPU count, and whether WORK can be seen from all of them.
  void CheckCluster() {
    const std::string partition = options_.partition.empty() ? "" : " -p " + ShellQuote(options_.partition);
    const CommandResult info = RunCommand("sinfo -h -N -o '%N %c'" + partition);
    if (!info.ok) {
      throw ExternalError(fmt::format("Slurm is not reachable: sinfo failed: {}", FirstLine(info.out)));
    }
    std::istringstream lines(info.out);
    std::set<std::string> nodes;
    for (std::string node, cpus; lines >> node >> cpus;) {
      nodes.insert(node);
      max_cpus_ = std::max(max_cpus_, std::atoi(cpus.c_str()));
    }
    if (nodes.empty()) {
      throw ExternalError(fmt::format("Slurm{} has no nodes (sinfo printed nothing)",
                                      options_.partition.empty() ? "" : " partition " + options_.partition));
    }
    const std::string local = LocalFileSystem(work_);
    if (nodes.size() > 1 && !local.empty() && !options_.allow_local_work) {
      ThrowInput("--work {}: is on a node-local file system ({}) and the Slurm partition has {} nodes; use a "
                 "folder every node mounts (NFS, Lustre, ...) or --slurm-allow-local-work",
                 work_.string(), local, nodes.size());
    }
  }

  int CpusFor(const Job& job) const {
    auto it = options_.cpus_by_type.find(job.type);
    const int wanted = it != options_.cpus_by_type.end() ? it->second : options_.cpus_per_task;
    if (max_cpus_ > 0 && wanted > max_cpus_) {
      spdlog::debug("[{}] {} CPUs wanted, the largest node has {}", job.id, wanted, max_cpus_);
      return max_cpus_;
    }
    return wanted;
  }

  SlurmJob Submit(const Job& job, const fs::path& dir, const std::map<std::string, std::string>& slurm_ids) {
    std::string name = job.id;
    for (char& c : name) c = (c == '/') ? '_' : c;
    const fs::path script = dir / (name + ".sh");
    const int cpus = CpusFor(job);
    std::string text = "#!/bin/bash\n";
    text += fmt::format("#SBATCH --job-name=mavis-{}\n#SBATCH --cpus-per-task={}\n#SBATCH --time={}\n", name, cpus,
                        options_.time_limit);
    text += fmt::format("#SBATCH --output={}\n", (dir / (name + ".%j.out")).string());
    if (!options_.partition.empty()) text += "#SBATCH --partition=" + options_.partition + "\n";
    if (!options_.memory.empty()) text += "#SBATCH --mem=" + options_.memory + "\n";
    // A node that does not mount the work folder fails at once, saying so.
    text += fmt::format("[ -f {0} ] || {{ echo \"error: the work folder {1} is not visible on node $(hostname): "
                        "use a folder every node mounts\" >&2; exit 97; }}\n",
                        ShellQuote((work_ / "run.json").string()), work_.string());
    // The global --threads goes before the subcommand: the job uses the CPUs it was given.
    text += "exec " + ShellQuote(job.command.at(0)) + fmt::format(" --threads {}", cpus);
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
    const CommandResult r = RunCommand(command);
    std::string id = FirstLine(r.out);
    id = id.substr(0, id.find(';'));
    if (!r.ok || id.empty() || id.find_first_not_of("0123456789") != std::string::npos) {
      throw ExternalError(fmt::format("[{}] sbatch {} failed: {}", job.id, script.string(), FirstLine(r.out)));
    }
    SlurmJob s;
    s.stage = job.id;
    s.type = job.type;
    s.id = id;
    s.log = dir / fmt::format("{}.{}.out", name, id);
    spdlog::info("[{}] submitted as Slurm job {} ({} CPUs{}), log {}", job.id, id, cpus,
                 deps.empty() ? "" : ", after " + deps, s.log.string());
    return s;
  }

  // Asks the controller for the states of the unfinished jobs; false when it cannot be reached.
  bool Poll(std::vector<SlurmJob>& jobs, std::string& problem) {
    std::string ids;
    for (const SlurmJob& j : jobs)
      if (!j.ended) ids += (ids.empty() ? "" : ",") + j.id;
    if (ids.empty()) return true;
    const CommandResult r = RunCommand("squeue -h -t all -o '%i|%T|%r' -j " + ids);
    std::map<std::string, std::pair<std::string, std::string>> seen;  // id -> state, reason
    static const std::regex row(R"((\d+)\|([A-Z_]+)\|(.*))");
    std::istringstream lines(r.out);
    for (std::string line; std::getline(lines, line);) {
      std::smatch m;
      if (std::regex_match(line, m, row)) seen[m[1]] = {m[2], m[3]};
    }
    // squeue fails on a list of only forgotten jobs ("Invalid job id"); anything else is the
    // controller not answering.
    if (!r.ok && r.out.find("Invalid job id") == std::string::npos) {
      problem = FirstLine(r.out);
      return false;
    }
    for (SlurmJob& j : jobs) {
      if (j.ended) continue;
      auto it = seen.find(j.id);
      if (it == seen.end()) {
        Forgotten(j);
      } else {
        j.state = it->second.first;
        j.reason = it->second.second;
      }
      if (TerminalStates().count(j.state) && !j.ended) End(j);
    }
    return true;
  }

  // The controller no longer lists the job (MinJobAge passed): accounting, if there is any.
  void Forgotten(SlurmJob& j) {
    const CommandResult r = RunCommand("sacct -n -P -X -o State,ExitCode -j " + j.id);
    const std::string line = FirstLine(r.out);
    const std::size_t bar = line.find('|');
    if (r.ok && bar != std::string::npos) {
      j.state = line.substr(0, bar);
      j.state = j.state.substr(0, j.state.find(' '));  // "CANCELLED by 0"
      j.exit_code = line.substr(bar + 1);
    } else {
      // Neither the controller nor accounting knows it: its outputs decide (RunStages checks).
      spdlog::warn("[{}] Slurm job {} is no longer known to the controller and there is no accounting ({}); "
                   "judging it by its outputs",
                   j.stage, j.id, FirstLine(r.out));
      j.state = "UNKNOWN";
      j.ended = true;
    }
  }

  void End(SlurmJob& j) {
    j.ended = true;
    if (j.exit_code.empty()) {
      const CommandResult r = RunCommand("scontrol -o show job " + j.id);
      static const std::regex exit_code(R"(\bExitCode=(\d+:\d+))");
      std::smatch m;
      if (r.ok && std::regex_search(r.out, m, exit_code)) j.exit_code = m[1];
    }
    if (j.state == "COMPLETED") {
      spdlog::info("[{}] Slurm job {} completed", j.stage, j.id);
    } else if (j.state == "CANCELLED" && j.reason == "DependencyNeverSatisfied") {
      spdlog::warn("[{}] Slurm job {} not run: a stage it needs failed", j.stage, j.id);
    } else {
      spdlog::error("[{}] Slurm job {} {} (exit code {}{}), log {}; its last lines:\n{}", j.stage, j.id, j.state,
                    j.exit_code.empty() ? "?" : j.exit_code, j.reason.empty() || j.reason == "None" ? "" : ", " + j.reason,
                    j.log.string(), LogTail(j.log, options_.log_tail_lines));
    }
  }

  void Cancel(const std::vector<SlurmJob>& jobs, const std::string& why) {
    std::string ids;
    for (const SlurmJob& j : jobs)
      if (!j.ended) ids += (ids.empty() ? "" : " ") + j.id;
    if (ids.empty()) return;
    const CommandResult r = RunCommand("scancel " + ids);
    if (r.ok) spdlog::warn("{}: cancelled Slurm jobs {}", why, ids);
    else spdlog::error("{}: scancel {} failed: {}", why, ids, FirstLine(r.out));
  }

  void Follow(std::vector<SlurmJob>& jobs) {
    auto unreachable_since = std::chrono::steady_clock::time_point::max();
    const auto slice = std::chrono::duration<double>(std::min(0.1, options_.poll_seconds));
    while (std::any_of(jobs.begin(), jobs.end(), [](const SlurmJob& j) { return !j.ended; })) {
      if (g_signal) {
        const int signal = g_signal;
        Cancel(jobs, signal == SIGINT ? "interrupted (SIGINT)" : "terminated (SIGTERM)");
        throw ExternalError(fmt::format("{}: the batch's Slurm jobs were cancelled; a rerun resubmits what is missing",
                                        signal == SIGINT ? "interrupted" : "terminated"));
      }
      std::string problem;
      const auto now = std::chrono::steady_clock::now();
      if (Poll(jobs, problem)) {
        unreachable_since = std::chrono::steady_clock::time_point::max();
      } else {
        if (unreachable_since == std::chrono::steady_clock::time_point::max()) {
          unreachable_since = now;
          spdlog::warn("the Slurm controller does not answer ({}); retrying for {:g} s", problem,
                       options_.controller_timeout_seconds);
        }
        if (std::chrono::duration<double>(now - unreachable_since).count() >= options_.controller_timeout_seconds) {
          std::string open;
          for (const SlurmJob& j : jobs)
            if (!j.ended) open += fmt::format("{}{} (job {})", open.empty() ? "" : ", ", j.stage, j.id);
          throw ExternalError(fmt::format("the Slurm controller has not answered for {:g} s ({}); not finished: {}. "
                                          "They may still be queued: rerun once the controller is back (finished "
                                          "stages are kept)",
                                          options_.controller_timeout_seconds, problem, open));
        }
      }
      const auto next = now + std::chrono::duration<double>(options_.poll_seconds);
      while (!g_signal && std::chrono::steady_clock::now() < next) std::this_thread::sleep_for(slice);
    }
    // The first job that failed on its own (not for want of a dependency) is the error.
    for (const SlurmJob& j : jobs) {
      if (j.state == "COMPLETED" || j.state == "UNKNOWN") continue;
      if (j.state == "CANCELLED" && j.reason == "DependencyNeverSatisfied") continue;
      int not_run = 0;
      for (const SlurmJob& k : jobs) not_run += k.state == "CANCELLED" && k.reason == "DependencyNeverSatisfied";
      const std::string error = LogError(j.log);
      throw ExternalError(fmt::format("stage {} failed: Slurm job {} {} (exit code {}), log {}{}{}", j.stage, j.id,
                                      j.state, j.exit_code.empty() ? "?" : j.exit_code, j.log.string(),
                                      error.empty() ? "" : ": " + error.substr(error.find("error: ") + 7),
                                      not_run ? fmt::format("; {} dependent stage(s) not run", not_run) : ""));
    }
    // Success is judged by RunStages from the stage outputs, which a failed job never commits.
  }

  fs::path work_;
  SlurmOptions options_;
  int max_cpus_ = 0;
};

}  // namespace

void SlurmOptions::Check() const {
  MAVIS_CHECK_INPUT(cpus_per_task > 0, "slurm.cpus_per_task must be positive, got {}", cpus_per_task);
  for (const auto& [type, cpus] : cpus_by_type)
    MAVIS_CHECK_INPUT(cpus > 0, "slurm.cpus_by_type.{} must be positive, got {}", type, cpus);
  MAVIS_CHECK_INPUT(poll_seconds > 0, "slurm.poll_seconds must be positive, got {}", poll_seconds);
  MAVIS_CHECK_INPUT(controller_timeout_seconds >= 0, "slurm.controller_timeout_seconds must not be negative, got {}",
                    controller_timeout_seconds);
  MAVIS_CHECK_INPUT(!time_limit.empty(), "slurm.time_limit must not be empty");
  MAVIS_CHECK_INPUT(std::regex_match(time_limit, std::regex(R"((\d+-)?\d+(:\d+){0,2})")),
                    "slurm.time_limit: '{}' is not a Slurm time (MM, HH:MM:SS or D-HH:MM:SS)", time_limit);
  MAVIS_CHECK_INPUT(memory.empty() || std::regex_match(memory, std::regex(R"(\d+[KMGT]?)")),
                    "slurm.memory: '{}' is not a Slurm size (e.g. 16G, 4000M)", memory);
  MAVIS_CHECK_INPUT(log_tail_lines >= 0, "slurm.log_tail_lines must not be negative, got {}", log_tail_lines);
}

std::unique_ptr<Executor> MakeSlurmExecutor(const fs::path& work, const SlurmOptions& options) {
  options.Check();
  return std::make_unique<SlurmExecutor>(work, options);
}

}  // namespace mavis
