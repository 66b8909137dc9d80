// Adam with one learning rate per Gaussian parameter group, state shaped like the model.
#pragma once

#include <array>
#include <cstdint>

#include "splatting/gaussians.h"

namespace mavis {

struct Adam {
  double beta1 = 0.9;
  double beta2 = 0.999;
  double epsilon = 1e-15;  // as the reference
  std::int64_t step = 0;
  Gaussians m, v;  // first and second moments, one entry per parameter

  // Moments for a model of `n` Gaussians, all zero.
  void Reset(std::size_t n);
  // One update; lr[g] for the groups in GaussiansT::ForEachGroup order. A group whose gradient
  // vector is empty is left alone (parameters and moments), e.g. higher SH updated less often.
  void Step(const std::array<double, 6>& lr, const Gaussians& grads, Gaussians* model);
};

}  // namespace mavis
