// datasets/nerfstudio: ReadNerfstudio of a transforms.json; what reads must also format.
#include "datasets/nerfstudio.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mavis;
  return fuzz::Run([&] {
    const NerfstudioDataset ds = ReadNerfstudio(fuzz::ScratchFile("transforms.json", fuzz::AsText(data, size)));
    (void)FormatNerfstudio(ds);
  });
}
