// Process-wide thread budget (the CLI's --threads) and a parallel-for over index ranges.
#pragma once

#include <cstddef>
#include <functional>

namespace mavis {

// 0 means "all hardware threads". Applies to every ParallelFor and TBB call that follows.
void SetNumThreads(int num_threads);
int NumThreads();

// Calls fn(begin, end) on disjoint chunks of [0, n) on up to NumThreads() threads.
void ParallelFor(std::size_t n, const std::function<void(std::size_t, std::size_t)>& fn, std::size_t grain = 1);

}  // namespace mavis
