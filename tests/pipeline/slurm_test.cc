// The Slurm executor against stand-ins for sbatch and squeue: it must submit every stage with
// afterok dependencies on its inputs and end with every stage committed. This binary is also
// the "mavis" the job scripts call: `slurm_test stage-run --work W --stage ID`.
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/fs.h"
#include "tests/pipeline/test_stages.h"
#include "pipeline/engine.h"
#include "pipeline/slurm.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

std::string g_self;


TEST(Slurm, SubmitsWithDependenciesAndCollectsOutputs) {
  const fs::path root = fs::temp_directory_path() / "mavis_slurm_test";
  fs::remove_all(root);
  const fs::path bin = root / "bin";
  fs::create_directories(bin);
  // sbatch: log the arguments, run the script at once, print a job id. squeue: nothing queued.
  WriteFileAtomic(bin / "sbatch",
                  "#!/bin/bash\necho \"$@\" >> " + (root / "sbatch.log").string() +
                      "\nn=$(wc -l < " + (root / "sbatch.log").string() + ")\nbash \"${@: -1}\" > /dev/null 2>&1\n"
                      "echo $((1000 + n))\n");
  WriteFileAtomic(bin / "squeue", "#!/bin/bash\nexit 0\n");
  fs::permissions(bin / "sbatch", fs::perms::owner_all);
  fs::permissions(bin / "squeue", fs::perms::owner_all);
  setenv("PATH", (bin.string() + ":" + std::getenv("PATH")).c_str(), 1);

  RunOptions options;
  options.work = root / "work";
  options.mavis_binary = g_self;
  SlurmOptions slurm;
  slurm.poll_seconds = 0.01;
  auto executor = MakeSlurmExecutor(options.work, slurm);
  const std::vector<StageSpec> specs = {{"a", "write", {{"text", "a"}}, {}, {}},
                                        {"b", "write", {{"text", "b"}}, {{"in", "a"}}, {}}};
  WorkLock lock(options.work);
  const auto out = RunStages(specs, options, *executor);
  EXPECT_EQ(ReadTextFile(out[1].dir / "out.txt"), "b+a");
  const std::string log = ReadTextFile(root / "sbatch.log");
  EXPECT_NE(log.find("--dependency=afterok:1001"), std::string::npos) << log;
  EXPECT_TRUE(fs::exists(options.work / ".slurm" / "a.sh"));
}

}  // namespace
}  // namespace mavis

int main(int argc, char** argv) {
  mavis::test::RegisterWriteStage();
  mavis::g_self = std::filesystem::canonical("/proc/self/exe").string();
  // As the job script calls it: slurm_test --threads N stage-run --work W --stage ID
  if (argc >= 8 && std::string(argv[3]) == "stage-run") {
    mavis::RunRecordedStage(argv[5], argv[7], false);
    return 0;
  }
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
