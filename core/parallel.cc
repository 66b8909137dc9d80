#include "core/parallel.h"

#include <algorithm>
#include <atomic>
#include <exception>
#include <memory>
#include <thread>
#include <vector>

#include <immintrin.h>
#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

namespace mavis {
namespace {
std::atomic<int> g_num_threads{0};
std::unique_ptr<tbb::global_control> g_control;

// MXCSR: the low six bits are the sticky exception flags, the rest the control bits.
constexpr unsigned kExceptionFlags = 0x3f;
constexpr unsigned kDefaultControl = 0x1f80;  // round to nearest, every exception masked

// Runs fn(begin, end) with this thread's control bits set to `control`, then restores them.
void RunInEnvironment(unsigned control, const std::function<void(std::size_t, std::size_t)>& fn, std::size_t begin,
                      std::size_t end) {
  const unsigned saved = _mm_getcsr();
  struct Restore {
    unsigned csr;
    ~Restore() { _mm_setcsr(csr); }
  } restore{saved};
  _mm_setcsr(control | (saved & kExceptionFlags));
  fn(begin, end);
}
}  // namespace

void ResetFloatingPointEnvironment() { _mm_setcsr(kDefaultControl | (_mm_getcsr() & kExceptionFlags)); }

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
  const unsigned control = _mm_getcsr() & ~kExceptionFlags;
#if defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define MAVIS_THREAD_SANITIZER 1  // clang's spelling; GCC defines __SANITIZE_THREAD__
#endif
#endif
#if defined(__SANITIZE_THREAD__) || defined(MAVIS_THREAD_SANITIZER)
  // ThreadSanitizer does not see the synchronisation of Debian's (uninstrumented) TBB and
  // reports its task recycling as races: under TSan the range is split over plain threads.
  const std::size_t chunks = std::min<std::size_t>(NumThreads(), (n + grain - 1) / std::max<std::size_t>(1, grain));
  const std::size_t step = (n + chunks - 1) / chunks;
  std::vector<std::exception_ptr> errors(chunks);
  std::vector<std::thread> threads;
  for (std::size_t c = 0; c < chunks; ++c) {
    threads.emplace_back([&, c] {
      try {
        RunInEnvironment(control, fn, c * step, std::min(n, (c + 1) * step));
      } catch (...) {
        errors[c] = std::current_exception();
      }
    });
  }
  for (auto& t : threads) t.join();
  for (const auto& e : errors) {
    if (e) std::rethrow_exception(e);
  }
#else
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, std::max<std::size_t>(1, grain)),
                    [&](const tbb::blocked_range<std::size_t>& r) { RunInEnvironment(control, fn, r.begin(), r.end()); });
#endif
}

}  // namespace mavis
