#include "core/parallel.h"

#include <algorithm>
#include <atomic>
#include <memory>
#include <thread>

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

namespace mavis {
namespace {
std::atomic<int> g_num_threads{0};
std::unique_ptr<tbb::global_control> g_control;
}  // namespace

void SetNumThreads(int num_threads) {
  g_num_threads = std::max(0, num_threads);
  g_control.reset();
  g_control = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                    static_cast<std::size_t>(NumThreads()));
}

int NumThreads() {
  const int n = g_num_threads.load();
  return n > 0 ? n : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

void ParallelFor(std::size_t n, const std::function<void(std::size_t, std::size_t)>& fn, std::size_t grain) {
  if (n == 0) return;
  if (NumThreads() == 1 || n <= grain) {
    fn(0, n);
    return;
  }
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, std::max<std::size_t>(1, grain)),
                    [&](const tbb::blocked_range<std::size_t>& r) { fn(r.begin(), r.end()); });
}

}  // namespace mavis
