// datasets/colmap: ReadColmapBinary of cameras.bin, images.bin and points3D.bin, given as
// one input split by fuzz::kSeparator (points3D.bin absent when there are only two parts).
#include "datasets/colmap.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return mavis::fuzz::RunOnFiles("colmap", {"cameras.bin", "images.bin", "points3D.bin"}, data, size,
                                 [](const std::filesystem::path& dir) { (void)mavis::ReadColmapBinary(dir); });
}
