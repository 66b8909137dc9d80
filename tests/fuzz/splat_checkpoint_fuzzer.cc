// splatting/trainer: ReadCheckpoint of a checkpoint.bin. The reader is file-local to
// trainer.cc, so this target compiles trainer.cc itself (mavis_fuzz_parsers leaves it out).
#include "splatting/trainer.cc"  // NOLINT(bugprone-suspicious-include)
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mavis;
  return fuzz::Run([&] { (void)ReadCheckpoint(fuzz::ScratchFile("checkpoint.bin", fuzz::AsText(data, size))); });
}
