// datasets/s3dis: ParseS3disPoints, the line parser of an S3DIS annotation file; the points
// it returns must be finite and must print and parse back to the same floats.
#include <cmath>
#include <cstdlib>

#include <fmt/format.h>

#include "datasets/s3dis.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mavis;
  return fuzz::Run([&] {
    std::vector<Eigen::Vector3f> points;
    ParseS3disPoints(fuzz::AsText(data, size), "fuzz.txt", &points);
    std::string text;
    for (const Eigen::Vector3f& p : points) {
      if (!p.allFinite()) {
        std::fprintf(stderr, "\n*** S3DIS parser returned a non-finite point\n");
        std::abort();
      }
      text += fmt::format("{} {} {} 0 0 0\n", p.x(), p.y(), p.z());
    }
    std::vector<Eigen::Vector3f> back;
    ParseS3disPoints(text, "formatted", &back);
    if (back != points) {
      std::fprintf(stderr, "\n*** S3DIS points changed when printed and parsed again\n");
      std::abort();
    }
  });
}
