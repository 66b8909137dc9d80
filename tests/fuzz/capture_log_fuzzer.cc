// datasets/capture_log: ReadCaptureLog of a folder whose files come from one input split by
// fuzz::kSeparator, in the order capture.json, poses.tum, frames.csv, imu.csv, poses_gt.tum,
// sparse.ply (missing trailing parts mean missing files). frames/000000.png .. 000002.png and
// lidar/000000.pcd exist (empty), so paths naming them pass the existence checks.
#include "datasets/capture_log.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mavis;
  static const std::filesystem::path dir = [] {
    auto d = fuzz::ScratchDir() / "log";
    std::filesystem::create_directories(d / "frames");
    std::filesystem::create_directories(d / "lidar");
    for (const char* f : {"frames/000000.png", "frames/000001.png", "frames/000002.png", "lidar/000000.pcd"}) {
      fuzz::WriteFile(d / f, "");
    }
    return d;
  }();
  fuzz::WriteParts(dir, {"capture.json", "poses.tum", "frames.csv", "imu.csv", "poses_gt.tum", "sparse.ply"},
                   fuzz::SplitParts(data, size, 6));
  return fuzz::Run([&] { (void)ReadCaptureLog(dir); });
}
