// quality/niqe: ParseNiqeModel of an OpenCV YAML model (mu 1x36, cov 36x36).
#include "quality/niqe.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mavis;
  return fuzz::Run([&] { (void)ParseNiqeModel(std::string(fuzz::AsText(data, size)), "fuzz.yml"); });
}
