// The floating-point environment (MXCSR: rounding, flush-to-zero, denormals-are-zero) of the
// calling thread and of the thread pool, for tests that a component leaves it as it found it.
#pragma once

#include <immintrin.h>

#include <mutex>
#include <set>

#include "core/parallel.h"

namespace mavis::test {

// The MXCSR control bits (without the sticky exception flags) seen on this thread and on every
// thread that runs a chunk of a ParallelFor.
inline std::set<unsigned> FloatEnvironments() {
  std::set<unsigned> seen;
  std::mutex m;
  seen.insert(_mm_getcsr() & ~0x3fu);
  ParallelFor(256, [&](std::size_t, std::size_t) {
    std::lock_guard lock(m);
    seen.insert(_mm_getcsr() & ~0x3fu);
  });
  return seen;
}

}  // namespace mavis::test
