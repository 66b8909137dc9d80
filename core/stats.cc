#include "core/stats.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace mavis {

double Quantile(std::vector<double> values, double q) {
  MAVIS_CHECK_INPUT(q >= 0 && q <= 1, "quantile: q must be in [0, 1], got {}", q);
  if (values.empty()) return 0.0;
  const auto at = values.begin() + static_cast<std::ptrdiff_t>(std::floor(q * static_cast<double>(values.size() - 1)));
  std::nth_element(values.begin(), at, values.end());
  return *at;
}

}  // namespace mavis
