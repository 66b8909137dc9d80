// splatting/gaussians: ReadGaussiansPly of an Inria 3DGS PLY (model.ply).
#include "splatting/gaussians.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mavis;
  return fuzz::Run([&] { (void)ReadGaussiansPly(fuzz::ScratchFile("model.ply", fuzz::AsText(data, size))); });
}
