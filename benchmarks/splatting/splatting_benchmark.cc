// Rasteriser throughput on fixed synthetic scenes (100 k and 500 k Gaussians, 640 x 480) at 1 and
// 2 threads. Run:
//   build-splat/benchmarks/splatting/splatting_benchmark --benchmark_out_format=json
//       --benchmark_out=benchmarks/results/splatting.json --benchmark_counters_tabular=true
// "pairs" counts Gaussian-pixel evaluations up to each pixel's last contributor (the work the
// backward pass repeats), summed over the image.
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <random>
#include <string>

#include <benchmark/benchmark.h>

#include "core/parallel.h"
#include "splatting/adam.h"
#include "splatting/loss.h"
#include "splatting/rasterizer.h"
#include "benchmarks/machine.h"

namespace mavis {
namespace {


// A trained-looking object: Gaussians filling a ball of radius 1 with scales that shrink as the
// count grows (constant coverage), seen from 3 m by a 640 x 480 camera with f = 600 px.
struct Scene {
  Gaussians model;
  RasterCamera camera;
  std::vector<float> target;
};

const Scene& GetScene(int n) {
  static std::map<int, std::unique_ptr<Scene>> cache;
  auto& s = cache[n];
  if (s) return *s;
  s = std::make_unique<Scene>();
  std::mt19937 rng(42);
  std::uniform_real_distribution<float> u(-1, 1);
  std::normal_distribution<float> normal(0, 1);
  Gaussians& m = s->model;
  m.Resize(n);
  const float base = std::log(0.02f * std::cbrt(100000.0f / n));
  for (int i = 0; i < n; ++i) {
    Eigen::Vector3f p;
    do p = Eigen::Vector3f(u(rng), u(rng), u(rng));
    while (p.squaredNorm() > 1);
    for (int k = 0; k < 3; ++k) {
      m.means[3 * i + k] = p[k];
      m.log_scales[3 * i + k] = base + 0.5f * u(rng);
      m.sh_dc[3 * i + k] = u(rng);
    }
    for (int k = 0; k < 4; ++k) m.rotations[4 * i + k] = normal(rng);
    m.opacities[i] = 2.0f * u(rng);
    for (int k = 0; k < 45; ++k) m.sh_rest[45 * i + k] = 0.05f * u(rng);
  }
  s->camera.width = 640, s->camera.height = 480;
  s->camera.fx = s->camera.fy = 600, s->camera.cx = 319.5, s->camera.cy = 239.5;
  s->camera.cam_from_world.translation = Eigen::Vector3d(0, 0, 3);
  s->target.assign(3 * 640 * 480, 0.5f);
  return *s;
}

double Pairs(const RasterState<float>& s) {
  double pairs = 0;
  for (auto v : s.n_contrib) pairs += double(v);
  return pairs;
}

void BM_Forward(benchmark::State& st) {
  const Scene& scene = GetScene(int(st.range(0)));
  SetNumThreads(int(st.range(1)));
  RasterState<float> s;
  std::vector<float> image(3 * 640 * 480);
  const float bg[3] = {0, 0, 0};
  for (auto _ : st) {
    RasterizeForward(scene.model, scene.camera, 3, bg, &s, image.data());
    benchmark::DoNotOptimize(image.data());
  }
  const double pairs = Pairs(s);
  st.counters["pairs_per_s"] = benchmark::Counter(pairs, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["it_per_s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["pairs"] = pairs;
  st.counters["tile_pairs"] = double(s.NumPairs());
  st.counters["visible"] = double(s.NumVisible());
}

void BM_Backward(benchmark::State& st) {
  const Scene& scene = GetScene(int(st.range(0)));
  SetNumThreads(int(st.range(1)));
  RasterState<float> s;
  std::vector<float> image(3 * 640 * 480), dl(3 * 640 * 480, 1e-6f);
  const float bg[3] = {0, 0, 0};
  RasterizeForward(scene.model, scene.camera, 3, bg, &s, image.data());
  Gaussians grads;
  grads.Resize(scene.model.size());
  for (auto _ : st) {
    grads.SetZero();
    RasterizeBackward(scene.model, scene.camera, dl.data(), &s, &grads);
    benchmark::DoNotOptimize(grads.means.data());
  }
  const double pairs = Pairs(s);
  st.counters["pairs_per_s"] = benchmark::Counter(pairs, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["it_per_s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
}

// One training iteration: forward, loss (L1 + SSIM) and its gradient, backward, Adam.
void BM_TrainStep(benchmark::State& st) {
  const Scene& scene = GetScene(int(st.range(0)));
  SetNumThreads(int(st.range(1)));
  Gaussians model = scene.model;
  RasterState<float> s;
  SsimWorkspace<float> ws;
  std::vector<float> image(3 * 640 * 480), dl(3 * 640 * 480);
  const float bg[3] = {0, 0, 0};
  Gaussians grads;
  Adam adam;
  adam.Reset(model.size());
  for (auto _ : st) {
    RasterizeForward(model, scene.camera, 3, bg, &s, image.data());
    PhotometricLoss(image.data(), scene.target.data(), 640, 480, 0.2f, &ws, dl.data());
    grads.Resize(model.size());
    grads.SetZero();
    RasterizeBackward(model, scene.camera, dl.data(), &s, &grads);
    adam.Step({1e-5, 5e-3, 1e-3, 0.05, 2.5e-3, 1.25e-4}, grads, &model);
  }
  st.counters["it_per_s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
}

void Args(benchmark::internal::Benchmark* b) {
  for (int n : {100000, 500000})
    for (int t : {1, 2}) b->Args({n, t});
  b->ArgNames({"gaussians", "threads"})->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(3.0);
}

BENCHMARK(BM_Forward)->Apply(Args);
BENCHMARK(BM_Backward)->Apply(Args);
BENCHMARK(BM_TrainStep)->Apply(Args);

}  // namespace
}  // namespace mavis

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  benchmark::AddCustomContext("cpu", mavis::CpuModel());
  benchmark::AddCustomContext("cores", mavis::Shell("nproc"));
  benchmark::AddCustomContext("load_average", mavis::LoadAverage());
  // See docs/splatting.md: AVX2 (the build targets x86-64-v3), 2 FMA pipes x 8 float lanes x 2.
  benchmark::AddCustomContext("roofline",
                              "peak 32 FLOP/cycle/core (AVX2 FMA) = 67 GFLOP/s/core at 2.1 GHz; forward ~35 FLOP, "
                              "backward ~90 FLOP per pixel evaluation; compute-bound (tile data in L1)");
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
