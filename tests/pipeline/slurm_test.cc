// The Slurm executor against stand-ins for sinfo, sbatch, squeue, scontrol and scancel (no
// daemons): submission with afterok dependencies and CPUs by stage type, job states from the
// controller (a failed job, its dependents, a controller that does not answer) and the check
// that the work folder is shared. tests/pipeline/slurm_cluster_test.cc runs a real one.
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"
#include "pipeline/engine.h"
#include "pipeline/slurm.h"
#include "tests/pipeline/stage_job.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

std::string Self() { return fs::canonical("/proc/self/exe").string(); }

// A fake cluster in ROOT/bin, first on PATH. sbatch runs the script at once (unless a
// dependency failed: then the job is CANCELLED for DependencyNeverSatisfied) and keeps the
// job's state in ROOT/jobs/<id>; squeue prints those states; sinfo prints `nodes` nodes of
// `cpus` CPUs. ROOT/controller_down makes squeue fail as an unreachable slurmctld does.
class FakeSlurm : public ::testing::Test {
 protected:
  void SetUp() override { Make(1, 2); }

  void Make(int nodes, int cpus) {
    root_ = fs::temp_directory_path() / "mavis_slurm_test";
    fs::remove_all(root_);
    const fs::path bin = root_ / "bin";
    fs::create_directories(bin);
    fs::create_directories(root_ / "jobs");
    const std::string r = root_.string();
    std::string sinfo = "#!/bin/bash\n";
    for (int i = 0; i < nodes; ++i) sinfo += fmt::format("echo 'node{} {}'\n", i, cpus);
    Write(bin / "sinfo", sinfo);
    Write(bin / "sbatch",
          "#!/bin/bash\necho \"$@\" >> " + r + "/sbatch.log\nid=$((1000 + $(wc -l < " + r + "/sbatch.log)))\n"
          "script=\"${@: -1}\"\nfor a in \"$@\"; do case $a in --dependency=afterok:*)\n"
          "  for d in $(echo ${a#--dependency=afterok:} | tr : ' '); do\n"
          "    grep -q '^COMPLETED' " + r + "/jobs/$d || { echo 'CANCELLED|DependencyNeverSatisfied|0:0' > " + r +
              "/jobs/$id; echo $id; exit 0; }\n"
          "  done;; esac; done\n"
          "out=$(grep -- '--output=' \"$script\" | sed 's/.*--output=//; s/%j/'$id'/')\n"
          "if SLURM_JOB_ID=$id bash \"$script\" > \"$out\" 2>&1; then echo 'COMPLETED|None|0:0' > " + r + "/jobs/$id;\n"
          "else echo \"FAILED|NonZeroExitCode|$?:0\" > " + r + "/jobs/$id; fi\necho $id\n");
    Write(bin / "squeue",
          "#!/bin/bash\n[ -e " + r + "/controller_down ] && { echo 'slurm_load_jobs error: Unable to contact slurm "
          "controller (connect failure)'; exit 1; }\n"
          "ids=${@: -1}\nfor id in $(echo $ids | tr , ' '); do s=$(cut -d'|' -f1,2 " + r +
              "/jobs/$id); echo \"$id|$s\"; done\n");
    Write(bin / "scontrol", "#!/bin/bash\necho \"JobId=${@: -1} ExitCode=$(cut -d'|' -f3 " + r + "/jobs/${@: -1})\"\n");
    Write(bin / "scancel", "#!/bin/bash\necho \"$@\" >> " + r + "/scancel.log\n");
    if (path_.empty()) path_ = std::getenv("PATH");
    setenv("PATH", (bin.string() + ":" + path_).c_str(), 1);
    options_.work = root_ / "work";
    options_.mavis_binary = Self();
    slurm_.poll_seconds = 0.01;
  }

  static void Write(const fs::path& file, const std::string& text) {
    WriteFileAtomic(file, text);
    fs::permissions(file, fs::perms::owner_all);
  }

  std::vector<StageOutcome> Run(const std::vector<StageSpec>& specs) {
    auto executor = MakeSlurmExecutor(options_.work, slurm_);
    WorkLock lock(options_.work);
    return RunStages(specs, options_, *executor);
  }

  fs::path root_;
  std::string path_;
  RunOptions options_;
  SlurmOptions slurm_;
};

TEST_F(FakeSlurm, SubmitsWithDependenciesAndCollectsOutputs) {
  const std::vector<StageSpec> specs = {{"a", "write", {{"text", "a"}}, {}, {}},
                                        {"b", "write", {{"text", "b"}}, {{"in", "a"}}, {}}};
  const auto out = Run(specs);
  EXPECT_EQ(ReadTextFile(out[1].dir / "out.txt"), "b+a");
  const std::string log = ReadTextFile(root_ / "sbatch.log");
  EXPECT_NE(log.find("--dependency=afterok:1001"), std::string::npos) << log;
  EXPECT_NE(ReadTextFile(options_.work / ".slurm" / "a.sh").find("--threads 2 'stage-run'"), std::string::npos);
  // The log is named after the job: a rerun's does not overwrite it.
  EXPECT_TRUE(fs::exists(options_.work / ".slurm" / "a.1001.out"));
  // Everything cached: nothing is submitted again.
  Run(specs);
  EXPECT_EQ(ReadTextFile(root_ / "sbatch.log"), log);
}

TEST_F(FakeSlurm, CpusByStageTypeCappedAtTheLargestNode) {
  Make(1, 4);
  slurm_.cpus_per_task = 1;
  slurm_.cpus_by_type = {{"sleep", 16}};
  Run({{"w", "write", {{"text", "w"}}, {}, {}}, {"s", "sleep", {{"text", "s"}}, {}, {}}});
  EXPECT_NE(ReadTextFile(options_.work / ".slurm" / "w.sh").find("--cpus-per-task=1\n"), std::string::npos);
  EXPECT_NE(ReadTextFile(options_.work / ".slurm" / "s.sh").find("--cpus-per-task=4\n"), std::string::npos);
  EXPECT_NE(ReadTextFile(options_.work / ".slurm" / "s.sh").find("--threads 4 'stage-run'"), std::string::npos);
}

TEST_F(FakeSlurm, AFailedJobIsNamedWithItsExitCodeAndLogAndItsDependentsDoNotRun) {
  const fs::path flag = root_ / "fail_now";
  WriteFileAtomic(flag, "");
  const std::vector<StageSpec> specs = test::FailingChain(flag);
  try {
    Run(specs);
    FAIL() << "a failed job must fail the run";
  } catch (const ExternalError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("stage bad failed: Slurm job 1002 FAILED (exit code 2:0)"), std::string::npos) << m;
    EXPECT_NE(m.find("bad.1002.out"), std::string::npos) << m;
    EXPECT_NE(m.find("fails on purpose"), std::string::npos) << m;  // the job's own error line
    EXPECT_NE(m.find("1 dependent stage(s) not run"), std::string::npos) << m;
  }
  // Fixed, the rerun submits only the failed stage and its dependent.
  fs::remove(flag);
  const auto out = Run(specs);
  EXPECT_EQ(ReadTextFile(out[2].dir / "out.txt"), "x+recovered");
  const std::string log = ReadTextFile(root_ / "sbatch.log");
  EXPECT_EQ(std::count(log.begin(), log.end(), '\n'), 5) << log;  // 3 + 2
}

TEST_F(FakeSlurm, AControllerThatDoesNotAnswerIsAnErrorNotAllDone) {
  WriteFileAtomic(root_ / "controller_down", "");
  slurm_.controller_timeout_seconds = 0.2;
  try {
    Run({{"a", "write", {{"text", "a"}}, {}, {}}});
    FAIL() << "an unreachable controller must fail the run";
  } catch (const ExternalError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("has not answered"), std::string::npos) << m;
    EXPECT_NE(m.find("Unable to contact slurm controller"), std::string::npos) << m;
    EXPECT_NE(m.find("a (job 1001)"), std::string::npos) << m;
  }
}

TEST_F(FakeSlurm, RefusesANodeLocalWorkFolderOnSeveralNodes) {
  if (!fs::is_directory("/dev/shm")) GTEST_SKIP() << "no /dev/shm (tmpfs) to stand for a node-local folder";
  Make(3, 2);
  options_.work = "/dev/shm/mavis_slurm_test_work";
  fs::remove_all(options_.work);
  EXPECT_THROW(Run({{"a", "write", {{"text", "a"}}, {}, {}}}), InputError);
  slurm_.allow_local_work = true;
  EXPECT_NO_THROW(Run({{"a", "write", {{"text", "a"}}, {}, {}}}));
  fs::remove_all(options_.work);
}

TEST(SlurmOptions, CheckNamesTheField) {
  SlurmOptions o;
  o.time_limit = "4 hours";
  EXPECT_THROW(o.Check(), InputError);
  o = {};
  o.memory = "16 GB";
  EXPECT_THROW(o.Check(), InputError);
  o = {};
  o.cpus_by_type["splat"] = 0;
  EXPECT_THROW(o.Check(), InputError);
  EXPECT_NO_THROW(SlurmOptions{}.Check());
}

}  // namespace
}  // namespace mavis
