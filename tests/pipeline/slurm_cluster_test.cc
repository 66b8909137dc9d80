// The Slurm executor on a real one-node Slurm (scripts/slurm-local: munged, slurmctld and slurmd
// on this machine): a batch with dependencies and a rerun that submits only what is missing, a
// failing job, a job cancelled mid-run, SIGTERM while following, and a controller that stops.
// Needs root and the Debian packages slurmctld, slurmd, slurm-client and munge (label slurm).
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <future>
#include <thread>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"
#include "pipeline/engine.h"
#include "pipeline/slurm.h"
#include "tests/pipeline/stage_job.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

const fs::path kClusterDir = "/tmp/mavis-slurm-test";
const std::string kScript = std::string(MAVIS_SOURCE_DIR) + "/scripts/slurm-local";
const std::string kEnv = "MAVIS_SLURM_DIR=" + kClusterDir.string() + " MAVIS_SLURM_PORT=6927 ";

struct Shelled {
  int status = -1;
  std::string output;  // stdout and stderr
};
Shelled Shell(const std::string& command) {
  Shelled r;
  FILE* pipe = ::popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return r;
  std::array<char, 4096> buf{};
  while (std::size_t n = std::fread(buf.data(), 1, buf.size(), pipe)) r.output.append(buf.data(), n);
  const int status = ::pclose(pipe);
  r.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string g_skip;  // why the cluster could not be started ("" when it runs)

class SlurmCluster : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (::geteuid() != 0) {
      g_skip = "needs root (slurmd runs the jobs as their owner)";
      return;
    }
    const auto r = Shell(kEnv + kScript + " start");
    if (r.status != 0) g_skip = "scripts/slurm-local start failed: " + r.output;
    setenv("SLURM_CONF", (kClusterDir / "slurm.conf").c_str(), 1);
  }
  static void TearDownTestSuite() {
    if (g_skip.empty()) Shell(kEnv + kScript + " stop");
  }

  void SetUp() override {
    if (!g_skip.empty()) GTEST_SKIP() << g_skip;
    const std::string name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    options_.work = fs::temp_directory_path() / ("mavis_slurm_cluster_" + name);
    fs::remove_all(options_.work);
    options_.mavis_binary = fs::canonical("/proc/self/exe").string();
    slurm_.poll_seconds = 0.2;
    slurm_.cpus_per_task = 1;
  }

  std::vector<StageOutcome> Run(const std::vector<StageSpec>& specs) {
    auto executor = MakeSlurmExecutor(options_.work, slurm_);
    WorkLock lock(options_.work);
    return RunStages(specs, options_, *executor);
  }

  // Logs of the jobs run for `stage` so far (one per submission).
  int Submissions(const std::string& stage) const {
    int n = 0;
    for (const auto& e : fs::directory_iterator(options_.work / ".slurm")) {
      const std::string f = e.path().filename().string();
      n += f.rfind(stage + ".", 0) == 0 && e.path().extension() == ".out";
    }
    return n;
  }

  // The Slurm job id of a stage once its job runs (waits up to 60 s).
  static std::string WaitUntilRunning(const std::string& stage) {
    for (int i = 0; i < 600; ++i) {
      const auto r = Shell("squeue -h -t running -o %i --name=mavis-" + stage);
      if (r.status == 0 && !r.output.empty()) return r.output.substr(0, r.output.find('\n'));
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return "";
  }

  static std::string State(const std::string& id) {
    const auto r = Shell("squeue -h -t all -o %T -j " + id);
    return r.output.substr(0, r.output.find('\n'));
  }

  RunOptions options_;
  SlurmOptions slurm_;
};

TEST_F(SlurmCluster, RunsABatchAndResubmitsOnlyWhatIsMissing) {
  std::vector<StageSpec> specs = {{"a", "write", {{"text", "a"}}, {}, {}},
                                  {"b", "write", {{"text", "b"}}, {{"in", "a"}}, {}}};
  auto out = Run(specs);
  EXPECT_EQ(ReadTextFile(out[1].dir / "out.txt"), "b+a");
  specs[1].params["text"] = "B";
  out = Run(specs);
  EXPECT_EQ(ReadTextFile(out[1].dir / "out.txt"), "B+a");
  EXPECT_EQ(Submissions("a"), 1);
  EXPECT_EQ(Submissions("b"), 2);
}

TEST_F(SlurmCluster, AFailedJobIsReportedAndTheRerunFinishesOnlyIt) {
  const fs::path flag = options_.work.string() + "_fail";
  WriteFileAtomic(flag, "");
  const std::vector<StageSpec> specs = test::FailingChain(flag);
  try {
    Run(specs);
    FAIL() << "the failing job must fail the run";
  } catch (const ExternalError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("stage bad failed: Slurm job"), std::string::npos) << m;
    EXPECT_NE(m.find("FAILED (exit code 2:0)"), std::string::npos) << m;
    EXPECT_NE(m.find("fails on purpose"), std::string::npos) << m;
    EXPECT_NE(m.find("1 dependent stage(s) not run"), std::string::npos) << m;
  }
  fs::remove(flag);
  const auto out = Run(specs);
  EXPECT_EQ(ReadTextFile(out[2].dir / "out.txt"), "x+recovered");
  EXPECT_EQ(Submissions("ok"), 1);
  EXPECT_EQ(Submissions("bad"), 2);
}

TEST_F(SlurmCluster, AJobCancelledMidRunIsNamedAndTheRerunFinishesOnlyIt) {
  const std::vector<StageSpec> specs = {{"a", "write", {{"text", "a"}}, {}, {}},
                                        {"s", "sleep", {{"seconds", 8.0}, {"text", "s"}}, {{"in", "a"}}, {}},
                                        {"t", "write", {{"text", "t"}}, {{"in", "s"}}, {}}};
  auto run = std::async(std::launch::async, [&] { return Run(specs); });
  const std::string id = WaitUntilRunning("s");
  ASSERT_FALSE(id.empty()) << "stage s never ran";
  Shell("scancel " + id);
  try {
    run.get();
    FAIL() << "a cancelled job must fail the run";
  } catch (const ExternalError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("stage s failed: Slurm job " + id + " CANCELLED"), std::string::npos) << m;
    EXPECT_NE(m.find("s." + id + ".out"), std::string::npos) << m;
  }
  const auto out = Run(specs);
  EXPECT_EQ(ReadTextFile(out[2].dir / "out.txt"), "t+s");
  EXPECT_EQ(Submissions("a"), 1);
  EXPECT_EQ(Submissions("s"), 2);
}

TEST_F(SlurmCluster, SigtermWhileFollowingCancelsTheBatchJobs) {
  const std::vector<StageSpec> specs = {{"long", "sleep", {{"seconds", 60.0}}, {}, {}},
                                        {"next", "write", {{"text", "n"}}, {{"in", "long"}}, {}}};
  auto run = std::async(std::launch::async, [&] { return Run(specs); });
  const std::string id = WaitUntilRunning("long");
  ASSERT_FALSE(id.empty()) << "stage long never ran";
  ::kill(::getpid(), SIGTERM);
  EXPECT_THROW(run.get(), ExternalError);
  std::string state;
  for (int i = 0; i < 100 && state != "CANCELLED"; ++i) {
    state = State(id);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_EQ(state, "CANCELLED");
}

TEST_F(SlurmCluster, AStoppedControllerIsAClearErrorNotAllDone) {
  slurm_.controller_timeout_seconds = 2.0;
  const std::vector<StageSpec> specs = {{"long", "sleep", {{"seconds", 60.0}}, {}, {}}};
  auto run = std::async(std::launch::async, [&] { return Run(specs); });
  const std::string id = WaitUntilRunning("long");
  ASSERT_FALSE(id.empty()) << "stage long never ran";
  const std::string pid = ReadTextFile(kClusterDir / "slurmctld.pid");
  ::kill(std::stoi(pid), SIGTERM);
  try {
    run.get();
    FAIL() << "a stopped controller must fail the run";
  } catch (const ExternalError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("has not answered for 2 s"), std::string::npos) << m;
    EXPECT_NE(m.find("long (job " + id + ")"), std::string::npos) << m;
  }
  // Back up for the other tests; the job it kept in its state is ended here.
  for (int i = 0; i < 50 && ::kill(std::stoi(pid), 0) == 0; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  const auto r = Shell(kEnv + kScript + " start");
  ASSERT_EQ(r.status, 0) << r.output;
  Shell("scancel " + id);
}

}  // namespace
}  // namespace mavis
