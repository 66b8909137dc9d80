#include "pipeline/engine.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <ctime>
#include <exception>
#include <map>
#include <mutex>
#include <thread>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/parallel.h"

namespace mavis {
namespace fs = std::filesystem;

namespace {

constexpr int kManifestVersion = 1;

class LocalExecutor : public Executor {
 public:
  explicit LocalExecutor(int parallel) : parallel_(parallel > 0 ? parallel : NumThreads()) {}

  void Execute(const std::vector<Job>& jobs) override {
    enum class State { kWaiting, kRunning, kDone, kFailed };
    std::map<std::string, State> state;
    for (const auto& job : jobs) state[job.id] = State::kWaiting;
    std::mutex mutex;
    std::condition_variable changed;
    std::exception_ptr first_error;

    auto worker = [&] {
      std::unique_lock lock(mutex);
      while (true) {
        const Job* next = nullptr;
        bool waiting = false;
        for (const auto& job : jobs) {
          if (state[job.id] != State::kWaiting) continue;
          bool ready = true, blocked = false;
          for (const auto& dep : job.after) {
            auto it = state.find(dep);
            const State s = it == state.end() ? State::kDone : it->second;
            if (s == State::kFailed) blocked = true;
            if (s != State::kDone) ready = false;
          }
          if (blocked) {
            state[job.id] = State::kFailed;  // a dependency failed: this one cannot run
            changed.notify_all();
            continue;
          }
          waiting = true;
          if (ready) {
            next = &job;
            break;
          }
        }
        if (next == nullptr) {
          if (!waiting) return;
          changed.wait(lock);
          continue;
        }
        state[next->id] = State::kRunning;
        lock.unlock();
        std::exception_ptr error;
        try {
          next->run();
        } catch (...) {
          error = std::current_exception();
        }
        lock.lock();
        state[next->id] = error ? State::kFailed : State::kDone;
        if (error && !first_error) first_error = error;
        changed.notify_all();
      }
    };
    const int threads = std::max(1, std::min<int>(parallel_, static_cast<int>(jobs.size())));
    std::vector<std::thread> pool;
    for (int i = 0; i < threads; ++i) pool.emplace_back(worker);
    for (auto& t : pool) t.join();
    if (first_error) std::rethrow_exception(first_error);
  }

 private:
  int parallel_;
};

std::string NowIso() {
  const std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  return buf;
}

nlohmann::json ListOutputs(const fs::path& dir) {
  nlohmann::json outputs = nlohmann::json::array();
  std::vector<fs::path> files;
  for (const auto& entry : fs::recursive_directory_iterator(dir)) {
    if (entry.is_regular_file() && entry.path().filename() != "manifest.json") files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  for (const auto& f : files) {
    outputs.push_back({{"path", fs::relative(f, dir).generic_string()}, {"bytes", fs::file_size(f)}});
  }
  return outputs;
}

nlohmann::json ReadJsonFile(const fs::path& path) {
  try {
    return nlohmann::json::parse(ReadTextFile(path));
  } catch (const nlohmann::json::exception& e) {
    ThrowInput("{}: not valid JSON: {}", path.string(), e.what());
  }
}

fs::path RunRecordPath(const fs::path& work) { return work / "run.json"; }

bool IsForced(const std::set<std::string>& force, const StageSpec& spec) {
  return force.count(spec.id) > 0 || force.count(spec.type) > 0;
}

}  // namespace

std::unique_ptr<Executor> MakeLocalExecutor(int parallel_stages) {
  return std::make_unique<LocalExecutor>(parallel_stages);
}

WorkLock::WorkLock(const fs::path& work) {
  fs::create_directories(work);
  const fs::path path = work / ".lock";
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  MAVIS_CHECK_INPUT(fd_ >= 0, "{}: cannot open the work folder's lock file", path.string());
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    char holder[64] = {0};
    const ssize_t n = ::pread(fd_, holder, sizeof(holder) - 1, 0);
    ::close(fd_);
    fd_ = -1;
    ThrowInput("work folder {} is in use by another mavis run ({}); wait for it or use another --work",
               work.string(), n > 0 ? std::string(holder, static_cast<std::size_t>(n)) : "unknown process");
  }
  const std::string me = fmt::format("pid {} since {}", ::getpid(), NowIso());
  if (::ftruncate(fd_, 0) == 0) {
    [[maybe_unused]] const ssize_t written = ::pwrite(fd_, me.data(), me.size(), 0);
  }
}

WorkLock::~WorkLock() {
  if (fd_ >= 0) {
    [[maybe_unused]] const int rc = ::ftruncate(fd_, 0);
    ::close(fd_);  // releases the flock
  }
}

fs::path StageDir(const fs::path& work, const std::string& id, const std::string& key) { return work / id / key; }

int RemoveStaleStaging(const fs::path& work) {
  int removed = 0;
  if (!fs::exists(work)) return 0;
  std::vector<fs::path> stale;
  for (auto it = fs::recursive_directory_iterator(work); it != fs::recursive_directory_iterator(); ++it) {
    const std::string name = it->path().filename().string();
    if (name.size() > 1 && name[0] == '.' && name.find(".tmp-") != std::string::npos) {
      stale.push_back(it->path());
      if (it->is_directory()) it.disable_recursion_pending();
    }
  }
  for (const auto& p : stale) {
    spdlog::warn("removing {} left by an interrupted run", fs::relative(p, work).string());
    fs::remove_all(p);
    ++removed;
  }
  return removed;
}

void ExecuteStage(const fs::path& work, const StageSpec& spec, const std::string& key,
                  const std::map<std::string, std::string>& dep_keys, bool force) {
  const fs::path final_dir = StageDir(work, spec.id, key);
  if (!force && fs::exists(final_dir / "manifest.json")) return;
  const StageType& type = FindStageType(spec.type);
  StagingDir staging(final_dir);
  StageContext ctx;
  ctx.stage_id = spec.id;
  ctx.out_dir = staging.path();
  ctx.params = spec.params;
  ctx.files = spec.files;
  nlohmann::json inputs = nlohmann::json::object();
  for (const auto& [name, dep] : spec.deps) {
    const std::string& dep_key = dep_keys.at(dep);
    ctx.inputs[name] = StageDir(work, dep, dep_key);
    inputs[name] = {{"stage", dep}, {"key", dep_key}};
  }
  nlohmann::json files = nlohmann::json::object();
  for (const auto& [name, path] : spec.files) files[name] = fs::absolute(path).string();

  spdlog::info("[{}] running", spec.id);
  const std::string started = NowIso();
  const auto t0 = std::chrono::steady_clock::now();
  nlohmann::json metrics = type.run(ctx);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  const nlohmann::json manifest = {{"format", "mavis-manifest"},
                                   {"format_version", kManifestVersion},
                                   {"stage", spec.id},
                                   {"type", spec.type},
                                   {"version", type.version},
                                   {"key", key},
                                   {"parameters", spec.params},
                                   {"inputs", inputs},
                                   {"files", files},
                                   {"outputs", ListOutputs(staging.path())},
                                   {"timings", {{"started", started}, {"seconds", seconds}}},
                                   {"metrics", metrics.is_null() ? nlohmann::json::object() : metrics}};
  WriteFileAtomic(staging.path() / "manifest.json", manifest.dump(2) + "\n");
  staging.Commit();
  spdlog::info("[{}] done in {:.1f} s", spec.id, seconds);
}

std::vector<StageOutcome> RunStages(const std::vector<StageSpec>& specs, const RunOptions& options,
                                    Executor& executor) {
  const std::vector<StageSpec> ordered = TopologicalOrder(specs);
  for (const auto& spec : ordered) FindStageType(spec.type);  // fail before any work on a typo
  const std::map<std::string, std::string> keys = ComputeKeys(ordered);

  // Record the graph first, merged with stages of earlier phases of the same batch.
  nlohmann::json record = fs::exists(RunRecordPath(options.work)) ? ReadJsonFile(RunRecordPath(options.work))
                                                                  : nlohmann::json::object();
  record["format"] = "mavis-run";
  record["format_version"] = 1;
  if (!record.contains("stages")) record["stages"] = nlohmann::json::object();
  for (const auto& spec : ordered) record["stages"][spec.id] = StageSpecToJson(spec);
  WriteFileAtomic(RunRecordPath(options.work), record.dump(2) + "\n");

  std::vector<Executor::Job> jobs;
  for (const auto& spec : ordered) {
    const bool force = IsForced(options.force, spec);
    const std::string& key = keys.at(spec.id);
    if (!force && fs::exists(StageDir(options.work, spec.id, key) / "manifest.json")) {
      spdlog::info("[{}] cached ({})", spec.id, key.substr(0, 12));
      continue;
    }
    Executor::Job job;
    job.id = spec.id;
    for (const auto& [name, dep] : spec.deps) job.after.push_back(dep);
    job.run = [&options, &keys, spec, force] { ExecuteStage(options.work, spec, keys.at(spec.id), keys, force); };
    job.command = {options.mavis_binary, "stage-run", "--work", options.work.string(), "--stage", spec.id};
    if (force) job.command.push_back("--force");
    jobs.push_back(std::move(job));
  }
  if (!jobs.empty()) executor.Execute(jobs);

  std::vector<StageOutcome> outcomes;
  for (const auto& spec : ordered) {
    StageOutcome o;
    o.id = spec.id;
    o.key = keys.at(spec.id);
    o.dir = StageDir(options.work, spec.id, o.key);
    o.cached = std::none_of(jobs.begin(), jobs.end(), [&](const Executor::Job& j) { return j.id == spec.id; });
    if (!fs::exists(o.dir / "manifest.json")) {
      throw std::runtime_error(fmt::format("stage '{}' finished without its outputs (a cluster job log is in {})",
                                           spec.id, (options.work / ".slurm").string()));
    }
    o.manifest = ReadJsonFile(o.dir / "manifest.json");
    outcomes.push_back(std::move(o));
  }
  return outcomes;
}

static std::vector<StageSpec> RecordedSpecs(const fs::path& work) {
  const fs::path record_path = RunRecordPath(work);
  MAVIS_CHECK_INPUT(fs::exists(record_path), "{}: no run recorded in this work folder (no run.json)", work.string());
  const nlohmann::json record = ReadJsonFile(record_path);
  std::vector<StageSpec> specs;
  for (const auto& [id, spec] : record.at("stages").items()) specs.push_back(StageSpecFromJson(spec));
  return TopologicalOrder(specs);
}

void RunRecordedStage(const fs::path& work, const std::string& id, bool force) {
  const std::vector<StageSpec> ordered = RecordedSpecs(work);
  auto it = std::find_if(ordered.begin(), ordered.end(), [&](const StageSpec& s) { return s.id == id; });
  MAVIS_CHECK_INPUT(it != ordered.end(), "{}: run.json has no stage '{}'", work.string(), id);
  const auto keys = ComputeKeys(ordered);
  for (const auto& [name, dep] : it->deps) {
    MAVIS_CHECK_INPUT(fs::exists(StageDir(work, dep, keys.at(dep)) / "manifest.json"),
                      "stage '{}' needs '{}', which has not completed", id, dep);
  }
  ExecuteStage(work, *it, keys.at(id), keys, force);
}

std::vector<StageStatus> WorkStatus(const fs::path& work) {
  const std::vector<StageSpec> ordered = RecordedSpecs(work);
  std::map<std::string, std::string> keys;
  try {
    keys = ComputeKeys(ordered);
  } catch (const InputError& e) {
    ThrowInput("{}: an input of the recorded run is gone: {}", work.string(), e.what());
  }
  std::vector<StageStatus> rows;
  for (const auto& spec : ordered) {
    StageStatus row;
    row.id = spec.id;
    row.key = keys.at(spec.id);
    const fs::path dir = StageDir(work, spec.id, row.key);
    if (fs::exists(dir / "manifest.json")) {
      row.state = StageState::kCached;
      row.manifest = ReadJsonFile(dir / "manifest.json");
    } else if (fs::exists(work / spec.id)) {
      // An output for other inputs or another version exists: the newest one is stale.
      fs::file_time_type newest = fs::file_time_type::min();
      for (const auto& entry : fs::directory_iterator(work / spec.id)) {
        if (fs::exists(entry.path() / "manifest.json") && entry.last_write_time() >= newest) {
          newest = entry.last_write_time();
          row.state = StageState::kStale;
          row.manifest = ReadJsonFile(entry.path() / "manifest.json");
        }
      }
    }
    rows.push_back(std::move(row));
  }
  return rows;
}

}  // namespace mavis
