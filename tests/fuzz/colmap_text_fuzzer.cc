// datasets/colmap: ReadColmapText of cameras.txt, images.txt and points3D.txt, given as
// one input split by fuzz::kSeparator (points3D.txt absent when there are only two parts).
#include "datasets/colmap.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return mavis::fuzz::RunOnFiles("colmap", {"cameras.txt", "images.txt", "points3D.txt"}, data, size,
                                 [](const std::filesystem::path& dir) { (void)mavis::ReadColmapText(dir); });
}
