#include "pipeline/engine.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <thread>

#include <immintrin.h>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"
#include "tests/pipeline/test_stages.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

using test::g_stage_runs;

// Test stage types: "write" (test_stages.h); "slow" writes a file, then sleeps for params.seconds before finishing.
void RegisterTestStages() {
  test::RegisterWriteStage();
  RegisterStageType({"slow", 1, [](const StageContext& ctx) {
                       ++g_stage_runs;
                       WriteFileAtomic(ctx.out_dir / "partial.txt", "half");
                       const auto start = std::chrono::steady_clock::now();
                       std::this_thread::sleep_for(std::chrono::duration<double>(ctx.params.value("seconds", 0.0)));
                       const auto end = std::chrono::steady_clock::now();
                       WriteFileAtomic(ctx.out_dir / "out.txt", "slow");
                       using us = std::chrono::microseconds;
                       return nlohmann::json{
                           {"start_us", std::chrono::duration_cast<us>(start.time_since_epoch()).count()},
                           {"end_us", std::chrono::duration_cast<us>(end.time_since_epoch()).count()}};
                     },
                     ""});
  RegisterStageType({"fail", 1, [](const StageContext&) -> nlohmann::json { ThrowInput("stage failed on purpose"); }, ""});
  // Leaves flush-to-zero and denormals-are-zero on, as a library might.
  RegisterStageType({"leave_ftz", 1, [](const StageContext& ctx) {
                       _mm_setcsr(_mm_getcsr() | 0x8040);
                       WriteFileAtomic(ctx.out_dir / "out.txt", "ftz");
                       return nlohmann::json::object();
                     },
                     ""});
  RegisterStageType({"record_fp", 1, [](const StageContext& ctx) {
                       WriteFileAtomic(ctx.out_dir / "out.txt", "fp");
                       return nlohmann::json{{"mxcsr", _mm_getcsr() & ~0x3fu}};
                     },
                     ""});
}

class Engine : public ::testing::Test {
 protected:
  void SetUp() override {
    RegisterTestStages();
    work_ = fs::temp_directory_path() / ("mavis_engine_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(work_);
    options_.work = work_;
  }
  std::vector<StageOutcome> Run(const std::vector<StageSpec>& specs) {
    WorkLock lock(work_);
    RemoveStaleStaging(work_);
    auto executor = MakeLocalExecutor(2);
    return RunStages(specs, options_, *executor);
  }
  std::vector<StageSpec> Chain(const std::string& text) {
    return {{"a", "write", {{"text", text}}, {}, {}}, {"b", "write", {{"text", "b"}}, {{"in", "a"}}, {}}};
  }
  int CountStaging() {
    int n = 0;
    for (const auto& e : fs::recursive_directory_iterator(work_)) n += e.path().filename().string().find(".tmp-") != std::string::npos;
    return n;
  }
  static int CountFiles(const fs::path& dir) {
    if (!fs::exists(dir)) return 0;
    int n = 0;
    for (const auto& e : fs::recursive_directory_iterator(dir)) n += e.is_regular_file();
    return n;
  }
  fs::path work_;
  RunOptions options_;
};

TEST_F(Engine, SecondRunIsCachedAndKeysFollowInputs) {
  g_stage_runs = 0;
  auto first = Run(Chain("x"));
  ASSERT_EQ(first.size(), 2u);
  EXPECT_FALSE(first[0].cached);
  EXPECT_EQ(ReadTextFile(first[1].dir / "out.txt"), "b+x");
  EXPECT_EQ(first[1].manifest["inputs"]["in"]["key"], first[0].key);
  EXPECT_EQ(first[0].manifest["metrics"]["length"], 1);
  EXPECT_EQ(g_stage_runs, 2);

  auto second = Run(Chain("x"));
  EXPECT_TRUE(second[0].cached && second[1].cached);
  EXPECT_EQ(g_stage_runs, 2);
  EXPECT_EQ(second[1].key, first[1].key);

  // A changed parameter upstream changes both keys; the status shows the old ones stale.
  auto changed = Run(Chain("y"));
  EXPECT_NE(changed[0].key, first[0].key);
  EXPECT_NE(changed[1].key, first[1].key);
  EXPECT_EQ(g_stage_runs, 4);
}

TEST_F(Engine, StatusReportsCachedStaleAndMissing) {
  const fs::path input = work_.string() + "_input.txt";
  WriteFileAtomic(input, "one");
  std::vector<StageSpec> specs = {{"read", "write", {{"text", "r"}}, {}, {{"file", input}}},
                                  {"after", "write", {}, {{"in", "read"}}, {}}};
  Run(specs);
  auto status = WorkStatus(work_);
  ASSERT_EQ(status.size(), 2u);
  EXPECT_EQ(status[0].state, StageState::kCached);
  EXPECT_EQ(status[1].manifest["metrics"]["length"], 6);
  WriteFileAtomic(input, "two");  // the input file changed: both stages are stale
  status = WorkStatus(work_);
  EXPECT_EQ(status[0].state, StageState::kStale);
  EXPECT_EQ(status[1].state, StageState::kStale);
  fs::remove_all(work_ / "after");
  EXPECT_EQ(WorkStatus(work_)[1].state, StageState::kMissing);
}

// Damage that keeps the size (a flipped byte) passes the size check and fails the content one.
void FlipFirstByte(const fs::path& file) {
  std::string bytes = ReadTextFile(file);
  bytes[0] = static_cast<char>(bytes[0] ^ 1);
  std::ofstream(file, std::ios::binary) << bytes;
}

TEST_F(Engine, TruncatedOutputIsDamagedInStatusAndRedoneByTheNextRun) {
  g_stage_runs = 0;
  const auto first = Run(Chain("xyz"));
  fs::resize_file(first[0].dir / "out.txt", 1);
  const auto status = WorkStatus(work_);
  EXPECT_EQ(status[0].state, StageState::kDamaged);
  EXPECT_NE(status[0].reason.find("out.txt has 1 bytes, the manifest records 3"), std::string::npos) << status[0].reason;
  EXPECT_EQ(status[1].state, StageState::kCached);
  const auto second = Run(Chain("xyz"));
  EXPECT_FALSE(second[0].cached);
  EXPECT_TRUE(second[1].cached);
  EXPECT_EQ(ReadTextFile(second[0].dir / "out.txt"), "xyz");
  EXPECT_EQ(g_stage_runs, 3);
  EXPECT_EQ(WorkStatus(work_)[0].state, StageState::kCached);
}

TEST_F(Engine, ChangedBytesAreFoundByVerifyAndBeforeADependentRuns) {
  g_stage_runs = 0;
  const auto first = Run(Chain("abc"));
  FlipFirstByte(first[0].dir / "out.txt");
  EXPECT_EQ(WorkStatus(work_, Verify::kSize)[0].state, StageState::kCached);
  const auto verified = WorkStatus(work_, Verify::kContent);
  EXPECT_EQ(verified[0].state, StageState::kDamaged);
  EXPECT_NE(verified[0].reason.find("differs from its recorded SHA-256"), std::string::npos);
  // Nothing runs, nothing reads it: the size check is all a fully cached run pays for.
  Run(Chain("abc"));
  EXPECT_EQ(g_stage_runs, 2);
  // b runs, so its input a is checked byte for byte first, found damaged and redone.
  options_.force = {"b"};
  const auto again = Run(Chain("abc"));
  EXPECT_FALSE(again[0].cached);
  EXPECT_EQ(g_stage_runs, 4);
  EXPECT_EQ(ReadTextFile(again[1].dir / "out.txt"), "b+abc");
}

TEST_F(Engine, TruncatedManifestIsDamagedNotFatal) {
  const auto first = Run(Chain("x"));
  fs::resize_file(first[1].dir / "manifest.json", 40);
  std::vector<StageStatus> status;
  ASSERT_NO_THROW(status = WorkStatus(work_));
  EXPECT_EQ(status[1].state, StageState::kDamaged);
  EXPECT_EQ(status[1].reason, "manifest.json is not valid JSON");
  const auto second = Run(Chain("x"));
  EXPECT_TRUE(second[0].cached);
  EXPECT_FALSE(second[1].cached);
  EXPECT_EQ(WorkStatus(work_)[1].state, StageState::kCached);
}

TEST_F(Engine, CodeChangeMakesStaleTheStagesOfThatCodeAndDownstreamOnly) {
  test::RegisterWriteStage("up", "up-v1");
  test::RegisterWriteStage("down", "down-v1");
  test::RegisterWriteStage("side", "side-v1");
  const std::vector<StageSpec> specs = {{"a", "up", {{"text", "a"}}, {}, {}},
                                        {"b", "down", {{"text", "b"}}, {{"in", "a"}}, {}},
                                        {"c", "side", {{"text", "c"}}, {}, {}}};
  g_stage_runs = 0;
  Run(specs);
  EXPECT_EQ(g_stage_runs, 3);

  test::RegisterWriteStage("up", "up-v2");  // a rebuild with up's sources changed
  auto status = WorkStatus(work_);
  EXPECT_EQ(status[0].state, StageState::kStale);
  EXPECT_EQ(status[0].reason, "code changed");
  EXPECT_EQ(status[1].state, StageState::kStale);
  EXPECT_EQ(status[1].reason, "an input's code changed");
  EXPECT_EQ(status[2].state, StageState::kCached);

  // On purpose: the old results of the same inputs are taken as they are.
  options_.ignore_code_changes = true;
  auto kept = Run(specs);
  EXPECT_EQ(g_stage_runs, 3);
  EXPECT_TRUE(kept[0].cached && kept[1].cached && kept[2].cached);

  options_.ignore_code_changes = false;
  auto redone = Run(specs);
  EXPECT_FALSE(redone[0].cached);
  EXPECT_FALSE(redone[1].cached);
  EXPECT_TRUE(redone[2].cached);
  EXPECT_EQ(g_stage_runs, 5);
  EXPECT_EQ(redone[0].manifest["code"], "up-v2");
  EXPECT_EQ(redone[0].manifest["input_key"], kept[0].manifest["input_key"]);

  // Parameters changed: stale for its inputs, whatever the code.
  auto changed = specs;
  changed[2].params["text"] = "C";
  std::ofstream(work_ / "run.json") << nlohmann::json{{"stages", {{"c", StageSpecToJson(changed[2])}}}}.dump();
  EXPECT_EQ(WorkStatus(work_)[0].reason, "inputs changed");
}

TEST_F(Engine, ForceRedoesOneStage) {
  g_stage_runs = 0;
  Run(Chain("x"));
  options_.force = {"a"};
  auto again = Run(Chain("x"));
  EXPECT_FALSE(again[0].cached);
  EXPECT_TRUE(again[1].cached);
  EXPECT_EQ(g_stage_runs, 3);
}

TEST_F(Engine, FailureStopsDependentsOnlyAndWritesNothing) {
  std::vector<StageSpec> specs = {{"bad", "fail", {}, {}, {}},
                                  {"after_bad", "write", {}, {{"in", "bad"}}, {}},
                                  {"independent", "write", {{"text", "ok"}}, {}, {}}};
  EXPECT_THROW(Run(specs), InputError);
  EXPECT_EQ(CountFiles(work_ / "bad"), 0);
  EXPECT_EQ(CountFiles(work_ / "after_bad"), 0);
  EXPECT_TRUE(fs::exists(work_ / "independent"));
  EXPECT_EQ(CountStaging(), 0);
}

// A stage computes in the default floating-point environment whatever ran before it in the
// process: here the calling thread starts with flush-to-zero (threads inherit it) and a stage
// before it sets it again.
TEST_F(Engine, EveryStageStartsInTheDefaultFloatingPointEnvironment) {
  const unsigned before = _mm_getcsr();
  _mm_setcsr(before | 0x8040);
  const std::vector<StageOutcome> out =
      Run({{"leaky", "leave_ftz", {}, {}, {}}, {"after", "record_fp", {}, {{"in", "leaky"}}, {}}});
  _mm_setcsr(before);
  ASSERT_EQ(out.size(), 2u);
  for (const StageOutcome& o : out)
    if (o.id == "after") {
      EXPECT_EQ(o.manifest["metrics"]["mxcsr"].get<unsigned>(), 0x1f80u);
    }
}

TEST_F(Engine, GraphErrorsAreInputErrors) {
  EXPECT_THROW(Run({{"a", "write", {}, {{"in", "nope"}}, {}}}), InputError);
  EXPECT_THROW(Run({{"a", "write", {}, {}, {}}, {"a", "write", {}, {}, {}}}), InputError);
  EXPECT_THROW(Run({{"a", "no-such-type", {}, {}, {}}}), InputError);
  EXPECT_THROW(Run({{"a", "write", {}, {{"in", "b"}}, {}}, {"b", "write", {}, {{"in", "a"}}, {}}}), InputError);
}

TEST_F(Engine, IndependentStagesRunInParallel) {
  std::vector<StageSpec> specs = {{"s1", "slow", {{"seconds", 0.3}}, {}, {}}, {"s2", "slow", {{"seconds", 0.3}, {"n", 2}}, {}, {}}};
  auto out = Run(specs);
  const auto& m1 = out[0].manifest["metrics"];
  const auto& m2 = out[1].manifest["metrics"];
  // The two sleeps overlap in time.
  EXPECT_LT(m1["start_us"].get<long long>(), m2["end_us"].get<long long>());
  EXPECT_LT(m2["start_us"].get<long long>(), m1["end_us"].get<long long>());
}

TEST_F(Engine, SigkillMidStageLeavesNoPartialStageAndTheNextRunCompletes) {
  std::vector<StageSpec> specs = {{"first", "write", {{"text", "1"}}, {}, {}},
                                  {"slow", "slow", {{"seconds", 30.0}}, {{"in", "first"}}, {}}};
  fs::create_directories(work_);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    try {
      Run(specs);
    } catch (...) {
    }
    _exit(0);
  }
  // Wait until the slow stage has started writing into its staging folder, then kill.
  bool started = false;
  for (int i = 0; i < 600 && !started; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    if (fs::exists(work_ / "slow")) {
      for (const auto& e : fs::recursive_directory_iterator(work_ / "slow")) started |= e.path().filename() == "partial.txt";
    }
  }
  ASSERT_TRUE(started);
  ::kill(child, SIGKILL);
  int status = 0;
  ::waitpid(child, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status));
  EXPECT_GT(CountStaging(), 0);  // the killed stage left only a hidden staging folder

  specs[1].params["seconds"] = 0.0;  // next run: same graph, a fast slow stage
  auto out = Run(specs);
  EXPECT_TRUE(out[0].cached);
  EXPECT_FALSE(out[1].cached);
  EXPECT_EQ(ReadTextFile(out[1].dir / "out.txt"), "slow");
  EXPECT_EQ(CountStaging(), 0);
}

TEST_F(Engine, SecondRunOnTheSameWorkFolderIsRefused) {
  fs::create_directories(work_);
  int ready[2];
  ASSERT_EQ(pipe(ready), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    WorkLock lock(work_);
    [[maybe_unused]] auto n = write(ready[1], "x", 1);
    std::this_thread::sleep_for(std::chrono::seconds(30));
    _exit(0);
  }
  char c;
  ASSERT_EQ(read(ready[0], &c, 1), 1);
  try {
    WorkLock lock(work_);
    ADD_FAILURE() << "a second lock was granted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("in use by another mavis run (pid"), std::string::npos) << e.what();
  }
  ::kill(child, SIGKILL);
  ::waitpid(child, nullptr, 0);
  WorkLock after(work_);  // the kernel released the dead holder's lock
}

TEST_F(Engine, ARunRejectedBeforeAnyWorkLeavesNothing) {
  EXPECT_THROW(Run({{"a", "no-such-type", {}, {}, {}}}), InputError);
  EXPECT_FALSE(fs::exists(work_));  // neither WORK/.lock nor the folder the lock made
  fs::create_directories(work_);
  WriteFileAtomic(work_ / "mine.txt", "the user's");
  EXPECT_THROW(Run({{"a", "no-such-type", {}, {}, {}}}), InputError);
  EXPECT_FALSE(fs::exists(work_ / ".lock"));
  EXPECT_TRUE(fs::exists(work_ / "mine.txt"));
}

}  // namespace
}  // namespace mavis
