#include "pipeline/engine.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <ctime>
#include <exception>
#include <map>
#include <mutex>
#include <optional>
#include <thread>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/hash.h"
#include "core/parallel.h"
#include "datasets/json_fields.h"

namespace mavis {
namespace fs = std::filesystem;

namespace {

// 2: outputs carry their SHA-256; the manifest records the input key and the code identity.
constexpr int kManifestVersion = 2;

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

// Stages start on several threads at once: gmtime_r, as std::gmtime's result is one static
// buffer that another stage's call overwrites (found by ThreadSanitizer, docs/testing.md).
std::string NowIso() {
  const std::time_t t = std::time(nullptr);
  std::tm utc{};
  ::gmtime_r(&t, &utc);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &utc);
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
    outputs.push_back(
        {{"path", fs::relative(f, dir).generic_string()}, {"bytes", fs::file_size(f)}, {"sha256", Sha256OfPath(f)}});
  }
  return outputs;
}

fs::path RunRecordPath(const fs::path& work) { return work / "run.json"; }

bool IsForced(const std::set<std::string>& force, const StageSpec& spec) {
  return force.count(spec.id) > 0 || force.count(spec.type) > 0;
}

struct Result {
  std::string key;
  nlohmann::json manifest;
};

// The newest usable result of stage `id` (any key) that `accept` takes, if any.
std::optional<Result> NewestResult(const fs::path& work, const std::string& id,
                                   const std::function<bool(const nlohmann::json&)>& accept) {
  std::optional<Result> best;
  fs::file_time_type newest = fs::file_time_type::min();
  std::error_code ec;
  if (!fs::is_directory(work / id, ec)) return best;
  for (const auto& entry : fs::directory_iterator(work / id)) {
    nlohmann::json manifest;
    if (!entry.is_directory() || entry.path().filename().string().front() == '.') continue;
    if (!CheckStageResult(entry.path(), Verify::kSize, &manifest).empty() || !accept(manifest)) continue;
    if (entry.last_write_time() >= newest) {
      newest = entry.last_write_time();
      best = Result{entry.path().filename().string(), std::move(manifest)};
    }
  }
  return best;
}

// --ignore-code-changes: a stage without a usable result for its key takes the newest usable
// result of the same inputs, whatever code made it.
ChooseKey ReuseAcrossCodeChanges(const fs::path& work) {
  return [work](const std::string& id, const std::string& input_key, const std::string& key) {
    if (CheckStageResult(StageDir(work, id, key), Verify::kSize).empty()) return key;
    const auto old = NewestResult(work, id, [&](const nlohmann::json& m) { return m.value("input_key", "") == input_key; });
    if (!old) return key;
    spdlog::warn("[{}] reusing the result {} of other code (--ignore-code-changes)", id, old->key.substr(0, 12));
    return old->key;
  };
}

ChooseKey KeyChoice(const fs::path& work, bool ignore_code_changes) {
  return ignore_code_changes ? ReuseAcrossCodeChanges(work) : ChooseKey{};
}

}  // namespace

std::unique_ptr<Executor> MakeLocalExecutor(int parallel_stages) {
  return std::make_unique<LocalExecutor>(parallel_stages);
}

WorkLock::WorkLock(const fs::path& work) : path_(work / ".lock") {
  created_work_ = !fs::exists(work);
  fs::create_directories(work);
  // The lock file is removed when the run ends, so a run that holds the lock must check that
  // the file it locked is still the one at the path (another run may have unlinked it in between).
  for (int attempt = 0;; ++attempt) {
    fd_ = ::open(path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    MAVIS_CHECK_INPUT(fd_ >= 0, "{}: cannot open the work folder's lock file", path_.string());
    if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      char holder[64] = {0};
      const ssize_t n = ::pread(fd_, holder, sizeof(holder) - 1, 0);
      ::close(fd_);
      fd_ = -1;
      ThrowInput("work folder {} is in use by another mavis run ({}); wait for it or use another --work",
                 work.string(), n > 0 ? std::string(holder, static_cast<std::size_t>(n)) : "unknown process");
    }
    struct stat locked {}, current {};
    if (::fstat(fd_, &locked) == 0 && ::stat(path_.c_str(), &current) == 0 && locked.st_ino == current.st_ino &&
        locked.st_dev == current.st_dev) {
      break;
    }
    ::close(fd_);
    fd_ = -1;
    MAVIS_CHECK_INPUT(attempt < 100, "{}: the lock file keeps changing; is another run starting and stopping?",
                      path_.string());
  }
  const std::string me = fmt::format("pid {} since {}", ::getpid(), NowIso());
  if (::ftruncate(fd_, 0) == 0) {
    [[maybe_unused]] const ssize_t written = ::pwrite(fd_, me.data(), me.size(), 0);
  }
}

WorkLock::~WorkLock() {
  if (fd_ < 0) return;
  ::unlink(path_.c_str());  // while still held: a waiting run then retries on a new file
  ::close(fd_);             // releases the flock
  // A run that was rejected before any work leaves no trace, not even the folder it made.
  std::error_code ec;
  if (created_work_ && fs::is_empty(path_.parent_path(), ec)) fs::remove(path_.parent_path(), ec);
}

fs::path StageDir(const fs::path& work, const std::string& id, const std::string& key) { return work / id / key; }

std::string CheckStageResult(const fs::path& dir, Verify level, nlohmann::json* manifest_out) {
  const fs::path path = dir / "manifest.json";
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return "manifest.json is missing";
  nlohmann::json manifest;
  try {
    manifest = nlohmann::json::parse(ReadTextFile(path));
  } catch (const std::exception&) {
    return "manifest.json is not valid JSON";
  }
  if (!manifest.is_object() || manifest.value("format", "") != "mavis-manifest" || !manifest.contains("outputs") ||
      !manifest["outputs"].is_array()) {
    return "manifest.json is not a mavis manifest";
  }
  if (manifest.value("format_version", 0) != kManifestVersion) {
    return fmt::format("manifest.json has format version {}, this mavis reads {}", manifest.value("format_version", 0),
                       kManifestVersion);
  }
  for (const auto& output : manifest["outputs"]) {
    std::string relative, sha256;
    std::uintmax_t bytes = 0;
    try {
      relative = output.at("path").get<std::string>();
      bytes = output.at("bytes").get<std::uintmax_t>();
      sha256 = output.at("sha256").get<std::string>();
    } catch (const nlohmann::json::exception&) {
      return "manifest.json has a malformed output entry";
    }
    // The manifest is ours, so a lexical check is enough; ResolveInside would resolve every
    // output's real path (a syscall per path component, for each of a log's thousands of frames).
    const fs::path normal = fs::path(relative).lexically_normal();
    if (normal.empty() || normal.is_absolute() || *normal.begin() == "..") {
      return fmt::format("manifest.json lists '{}', outside the result", relative);
    }
    const fs::path file = dir / normal;
    const std::uintmax_t size = fs::file_size(file, ec);
    if (ec) return fmt::format("{} is missing", relative);
    if (size != bytes) return fmt::format("{} has {} bytes, the manifest records {}", relative, size, bytes);
    if (level == Verify::kContent && Sha256OfPath(file) != sha256) {
      return fmt::format("{} differs from its recorded SHA-256", relative);
    }
  }
  if (manifest_out != nullptr) *manifest_out = std::move(manifest);
  return "";
}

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

void ExecuteStage(const fs::path& work, const StageSpec& spec, const std::string& key, const std::string& input_key,
                  const std::map<std::string, std::string>& dep_keys, bool force) {
  const fs::path final_dir = StageDir(work, spec.id, key);
  if (!force && CheckStageResult(final_dir, Verify::kSize).empty()) return;
  const StageType& type = FindStageType(spec.type);
  for (const auto& [name, dep] : spec.deps) {
    const std::string problem = CheckStageResult(StageDir(work, dep, dep_keys.at(dep)), Verify::kSize);
    MAVIS_CHECK_INPUT(problem.empty(), "stage '{}' needs the result of '{}', which is missing or damaged ({}); run the batch again",
                      spec.id, dep, problem);
  }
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
  // Whatever ran before in this process (another stage's libraries) must not change this one's
  // numbers: the demo's splat model differed by 2 dB after a flight left flush-to-zero on.
  ResetFloatingPointEnvironment();
  nlohmann::json metrics = type.run(ctx);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  const nlohmann::json manifest = {{"format", "mavis-manifest"},
                                   {"format_version", kManifestVersion},
                                   {"stage", spec.id},
                                   {"type", spec.type},
                                   {"version", type.version},
                                   {"key", key},
                                   {"input_key", input_key},
                                   {"code", type.code},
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
  const StageKeys keys = ComputeKeys(ordered, KeyChoice(options.work, options.ignore_code_changes));

  // Record the graph first, merged with stages of earlier phases of the same batch.
  nlohmann::json record = nlohmann::json::object();
  if (fs::exists(RunRecordPath(options.work))) {
    try {
      record = ReadJsonFile(RunRecordPath(options.work));
    } catch (const InputError& e) {
      spdlog::warn("{}; recording the graph anew", e.what());
    }
    if (!record.is_object()) record = nlohmann::json::object();
  }
  record["format"] = "mavis-run";
  record["format_version"] = 1;
  if (!record.contains("stages") || !record["stages"].is_object()) record["stages"] = nlohmann::json::object();
  for (const auto& spec : ordered) record["stages"][spec.id] = StageSpecToJson(spec);
  WriteFileAtomic(RunRecordPath(options.work), record.dump(2) + "\n");

  // What runs: forced stages, stages without a result, and damaged results (forced, so the
  // job replaces them).
  std::map<std::string, bool> redo;  // id -> force
  for (const auto& spec : ordered) {
    const fs::path dir = StageDir(options.work, spec.id, keys.key.at(spec.id));
    if (IsForced(options.force, spec)) {
      redo[spec.id] = true;
    } else if (!fs::exists(dir)) {
      redo[spec.id] = false;
    } else if (const std::string problem = CheckStageResult(dir, Verify::kSize); !problem.empty()) {
      spdlog::warn("[{}] cached result is damaged ({}); redoing it", spec.id, problem);
      redo[spec.id] = true;
    } else {
      spdlog::info("[{}] cached ({})", spec.id, keys.key.at(spec.id).substr(0, 12));
    }
  }
  // Before a stage runs, the cached results it reads are checked byte for byte.
  std::set<std::string> checked;
  for (bool grew = true; grew;) {
    grew = false;
    for (const auto& spec : ordered) {
      if (!redo.count(spec.id)) continue;
      for (const auto& [name, dep] : spec.deps) {
        if (redo.count(dep) || !checked.insert(dep).second) continue;
        const std::string problem = CheckStageResult(StageDir(options.work, dep, keys.key.at(dep)), Verify::kContent);
        if (problem.empty()) continue;
        spdlog::warn("[{}] cached result is damaged ({}); redoing it", dep, problem);
        redo[dep] = true;
        grew = true;
      }
    }
  }

  std::vector<Executor::Job> jobs;
  for (const auto& spec : ordered) {
    if (!redo.count(spec.id)) continue;
    const bool force = redo.at(spec.id);
    Executor::Job job;
    job.id = spec.id;
    job.type = spec.type;
    for (const auto& [name, dep] : spec.deps) job.after.push_back(dep);
    job.run = [&options, &keys, spec, force] {
      ExecuteStage(options.work, spec, keys.key.at(spec.id), keys.input.at(spec.id), keys.key, force);
    };
    job.command = {options.mavis_binary, "stage-run", "--work", options.work.string(), "--stage", spec.id};
    if (force) job.command.push_back("--force");
    if (options.ignore_code_changes) job.command.push_back("--ignore-code-changes");
    jobs.push_back(std::move(job));
  }
  if (!jobs.empty()) executor.Execute(jobs);

  std::vector<StageOutcome> outcomes;
  for (const auto& spec : ordered) {
    StageOutcome o;
    o.id = spec.id;
    o.key = keys.key.at(spec.id);
    o.dir = StageDir(options.work, spec.id, o.key);
    o.cached = !redo.count(spec.id);
    if (!CheckStageResult(o.dir, Verify::kSize, &o.manifest).empty()) {
      throw std::runtime_error(fmt::format("stage '{}' finished without its outputs (a cluster job log is in {})",
                                           spec.id, (options.work / ".slurm").string()));
    }
    outcomes.push_back(std::move(o));
  }
  return outcomes;
}

static std::vector<StageSpec> RecordedSpecs(const fs::path& work) {
  const fs::path record_path = RunRecordPath(work);
  MAVIS_CHECK_INPUT(fs::exists(record_path), "{}: no run recorded in this work folder (no run.json)", work.string());
  const nlohmann::json record = ReadJsonFile(record_path);
  MAVIS_CHECK_INPUT(record.is_object() && record.contains("stages") && record["stages"].is_object(),
                    "{}: no 'stages' recorded", record_path.string());
  std::vector<StageSpec> specs;
  for (const auto& [id, spec] : record["stages"].items()) specs.push_back(StageSpecFromJson(spec));
  return TopologicalOrder(specs);
}

void RunRecordedStage(const fs::path& work, const std::string& id, bool force, bool ignore_code_changes) {
  const std::vector<StageSpec> ordered = RecordedSpecs(work);
  auto it = std::find_if(ordered.begin(), ordered.end(), [&](const StageSpec& s) { return s.id == id; });
  MAVIS_CHECK_INPUT(it != ordered.end(), "{}: run.json has no stage '{}'", work.string(), id);
  const StageKeys keys = ComputeKeys(ordered, KeyChoice(work, ignore_code_changes));
  ExecuteStage(work, *it, keys.key.at(id), keys.input.at(id), keys.key, force);
}

std::vector<StageStatus> WorkStatus(const fs::path& work, Verify level) {
  const std::vector<StageSpec> ordered = RecordedSpecs(work);
  StageKeys keys;
  try {
    keys = ComputeKeys(ordered);
  } catch (const InputError& e) {
    ThrowInput("{}: an input of the recorded run is gone: {}", work.string(), e.what());
  }
  std::vector<StageStatus> rows;
  for (const auto& spec : ordered) {
    StageStatus row;
    row.id = spec.id;
    row.key = keys.key.at(spec.id);
    const fs::path dir = StageDir(work, spec.id, row.key);
    if (fs::exists(dir)) {
      row.reason = CheckStageResult(dir, level, &row.manifest);
      row.state = row.reason.empty() ? StageState::kCached : StageState::kDamaged;
    } else if (auto newest = NewestResult(work, spec.id, [](const nlohmann::json&) { return true; })) {
      // A result for other inputs or other code exists: the newest one is stale.
      row.state = StageState::kStale;
      row.manifest = std::move(newest->manifest);
      if (row.manifest.value("input_key", "") != keys.input.at(spec.id)) row.reason = "inputs changed";
      else if (row.manifest.value("code", "") != FindStageType(spec.type).code) row.reason = "code changed";
      else row.reason = "an input's code changed";
    }
    rows.push_back(std::move(row));
  }
  return rows;
}

}  // namespace mavis
