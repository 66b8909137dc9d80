// pipeline/config: ParseConfigText of batch YAML or JSON; the result must serialise.
#include "pipeline/config.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mavis;
  return fuzz::Run([&] { (void)ParseConfigText(std::string(fuzz::AsText(data, size)), "fuzz.yaml").dump(); });
}
