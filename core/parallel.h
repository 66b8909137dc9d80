// Process-wide thread budget (the CLI's --threads) and a parallel-for over index ranges.
#pragma once

#include <cstddef>
#include <functional>

namespace mavis {

// 0 means "all hardware threads". Applies to every ParallelFor and TBB call that follows.
void SetNumThreads(int num_threads);
int NumThreads();

// Calls fn(begin, end) on disjoint chunks of [0, n) on up to NumThreads() threads. Every chunk
// runs in the caller's floating-point environment (rounding, flush-to-zero, denormals-are-zero),
// whatever a library left on the pool thread that runs it, so results do not depend on which
// thread ran what.
void ParallelFor(std::size_t n, const std::function<void(std::size_t, std::size_t)>& fn, std::size_t grain = 1);

// Restores the default floating-point environment on this thread: round to nearest, denormals
// kept (no flush-to-zero, no denormals-are-zero). A library that sets those modes and leaves
// them (one in the flight stage does) would otherwise change the numbers of whatever the
// process computes next; the stage engine calls this before every stage.
void ResetFloatingPointEnvironment();

}  // namespace mavis
