// datasets/point_cloud: ReadCloud of a .ply (input starting with "ply") or else a .pcd file.
#include "datasets/point_cloud.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mavis;
  const std::string_view text = fuzz::AsText(data, size);
  const char* name = text.substr(0, 3) == "ply" ? "cloud.ply" : "cloud.pcd";
  return fuzz::Run([&] { (void)ReadCloud(fuzz::ScratchFile(name, text)); });
}
