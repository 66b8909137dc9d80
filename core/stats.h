// Order statistics of samples.
#pragma once

#include <vector>

namespace mavis {

// The q-quantile (q in [0, 1]) of `values`: the element of rank ⌊q·(n − 1)⌋ (0 when empty). Takes
// the values by copy and partially reorders the copy (std::nth_element, O(n)).
double Quantile(std::vector<double> values, double q);

}  // namespace mavis
