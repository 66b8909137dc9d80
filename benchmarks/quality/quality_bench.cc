// NIQE throughput: one 640×480 frame on one thread, the nine reference images on one thread
// (the figure compared with niqe_ref.py by run.sh), and a batch of 640×480 frames on all threads.
#include <filesystem>
#include <vector>

#include <benchmark/benchmark.h>

#include "core/image.h"
#include "core/parallel.h"
#include "quality/niqe.h"
#include "quality/synthetic.h"

namespace mavis {
namespace {

const std::filesystem::path kImages = std::filesystem::path(MAVIS_SHARED_DIR) / "niqe" / "images";

void BM_Niqe640x480OneThread(benchmark::State& state) {
  SetNumThreads(1);
  const cv::Mat frame = SyntheticTexture(640, 480, 7);
  for (auto _ : state) benchmark::DoNotOptimize(NiqeScore(frame, DefaultNiqeModel()));
  state.counters["frames_per_s"] = benchmark::Counter(state.iterations(), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Niqe640x480OneThread)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_NiqeReferenceImagesOneThread(benchmark::State& state) {
  SetNumThreads(1);
  std::vector<cv::Mat> images;
  if (std::filesystem::is_directory(kImages)) {
    for (const auto& p : CollectImages({kImages})) images.push_back(ReadImage(p));
  }
  if (images.empty()) {
    state.SkipWithError("shared/niqe/images is absent");
    return;
  }
  double pixels = 0;
  for (const cv::Mat& m : images) pixels += m.total();
  for (auto _ : state) {
    for (const cv::Mat& m : images) benchmark::DoNotOptimize(NiqeScore(m, DefaultNiqeModel()));
  }
  state.counters["images"] = images.size();
  state.counters["megapixels_per_s"] = benchmark::Counter(state.iterations() * pixels / 1e6, benchmark::Counter::kIsRate);
}
BENCHMARK(BM_NiqeReferenceImagesOneThread)->Unit(benchmark::kMillisecond)->UseRealTime();

// 100 frames scored in parallel over frames on `threads` threads.
void BM_Niqe640x480Batch(benchmark::State& state) {
  SetNumThreads(static_cast<int>(state.range(0)));
  std::vector<cv::Mat> frames;
  for (int i = 0; i < 8; ++i) frames.push_back(SyntheticTexture(640, 480, 30 + i));
  constexpr std::size_t kBatch = 100;
  for (auto _ : state) {
    ParallelFor(kBatch, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) benchmark::DoNotOptimize(NiqeScore(frames[i % frames.size()], DefaultNiqeModel()));
    });
  }
  state.counters["threads"] = state.range(0);
  state.counters["frames_per_s"] = benchmark::Counter(state.iterations() * kBatch, benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Niqe640x480Batch)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace mavis

BENCHMARK_MAIN();
