#include "core/parallel.h"

#include <immintrin.h>
#include <tbb/parallel_for.h>

#include <gtest/gtest.h>

#include "tests/float_environment.h"

namespace mavis {
namespace {

constexpr unsigned kFlushToZero = 0x8000, kDenormalsAreZero = 0x0040;

TEST(ParallelFor, CoversTheRangeOnce) {
  std::vector<int> hits(1000, 0);
  ParallelFor(hits.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) ++hits[i];
  });
  for (int h : hits) EXPECT_EQ(h, 1);
}

// A library that sets flush-to-zero on the pool's threads and leaves it there must not change
// what a later ParallelFor computes: every chunk runs in the caller's environment.
TEST(ParallelFor, ChunksRunInTheCallersFloatingPointEnvironment) {
  const unsigned mine = _mm_getcsr() & ~0x3fu;
  tbb::parallel_for(0, 4096, [](int) { _mm_setcsr(_mm_getcsr() | kFlushToZero | kDenormalsAreZero); });
  _mm_setcsr(mine | (_mm_getcsr() & 0x3fu));  // the loop ran on this thread too
  EXPECT_EQ(test::FloatEnvironments(), std::set<unsigned>{mine});
  _mm_setcsr(_mm_getcsr() | kFlushToZero | kDenormalsAreZero);
  EXPECT_EQ(test::FloatEnvironments(), std::set<unsigned>{mine | kFlushToZero | kDenormalsAreZero});
  ResetFloatingPointEnvironment();
  EXPECT_EQ(_mm_getcsr() & ~0x3fu, 0x1f80u);
  tbb::parallel_for(0, 4096, [](int) { ResetFloatingPointEnvironment(); });
}

}  // namespace
}  // namespace mavis
