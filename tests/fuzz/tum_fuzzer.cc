// datasets/tum: ParseTum; what parses must format and parse back to the same poses.
#include <cstdlib>

#include "datasets/tum.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mavis;
  return fuzz::Run([&] {
    const std::vector<TimedPose> poses = ParseTum(std::string(fuzz::AsText(data, size)), "fuzz.tum");
    const std::vector<TimedPose> back = ParseTum(FormatTum(poses), "formatted");
    bool same = back.size() == poses.size();
    for (std::size_t i = 0; same && i < poses.size(); ++i) {
      same = back[i].timestamp == poses[i].timestamp && back[i].pose.translation == poses[i].pose.translation &&
             back[i].pose.rotation.coeffs() == poses[i].pose.rotation.coeffs();
    }
    if (!same) {
      std::fprintf(stderr, "\n*** TUM format/parse round trip changed the poses\n");
      std::abort();
    }
  });
}
