// Lets a test binary be the `mavis` a cluster job script calls: when started as
// `BINARY --threads N stage-run --work W --stage ID [--force]`, it runs that recorded stage and
// exits before any test starts (printing "error: ..." and exiting 2 when the stage throws, as
// mavis does). Stage types: "write" (test_stages.h); "sleep", which waits `seconds` before
// writing; "fail", which throws while the file named by `fail_if` exists.
#pragma once

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "core/error.h"
#include "pipeline/engine.h"
#include "tests/pipeline/test_stages.h"

namespace mavis::test {

inline void RegisterJobStages() {
  RegisterWriteStage();
  RegisterStageType({"sleep", 1, [](const StageContext& ctx) {
                       std::this_thread::sleep_for(std::chrono::duration<double>(ctx.params.value("seconds", 0.0)));
                       WriteFileAtomic(ctx.out_dir / "out.txt", ctx.params.value("text", ""));
                       return nlohmann::json::object();
                     },
                     ""});
  RegisterStageType({"fail", 1, [](const StageContext& ctx) {
                       const std::string flag = ctx.params.value("fail_if", "");
                       MAVIS_CHECK_INPUT(!std::filesystem::exists(flag), "stage {} fails on purpose ({} exists)",
                                         ctx.stage_id, flag);
                       WriteFileAtomic(ctx.out_dir / "out.txt", "recovered");
                       return nlohmann::json::object();
                     },
                     ""});
}

// ok → bad → after: a stage that fails while `flag` exists, between a good one and a dependent.
inline std::vector<StageSpec> FailingChain(const std::filesystem::path& flag) {
  return {{"ok", "write", {{"text", "ok"}}, {}, {}},
          {"bad", "fail", {{"fail_if", flag.string()}}, {{"in", "ok"}}, {}},
          {"after", "write", {{"text", "x"}}, {{"in", "bad"}}, {}}};
}

inline const bool g_ran_as_stage_job = [] {
  RegisterJobStages();
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  std::vector<std::string> args;
  for (std::string arg; std::getline(in, arg, '\0');) args.push_back(arg);
  if (args.size() < 8 || args[3] != "stage-run") return false;
  try {
    RunRecordedStage(args[5], args[7], args.size() > 8 && args[8] == "--force");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    std::exit(2);
  }
  std::exit(0);
}();

}  // namespace mavis::test
