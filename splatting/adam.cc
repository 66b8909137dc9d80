#include "splatting/adam.h"

#include <cmath>

#include "core/parallel.h"

namespace mavis {

void Adam::Reset(std::size_t n) {
  m.Resize(n), v.Resize(n);
  m.SetZero(), v.SetZero();
}

void Adam::Step(const std::array<double, 6>& lr, const Gaussians& grads, Gaussians* model) {
  ++step;
  const float b1 = float(beta1), b2 = float(beta2), eps = float(epsilon);
  const double bc1 = 1.0 - std::pow(beta1, double(step)), bc2 = 1.0 - std::pow(beta2, double(step));
  std::vector<float>* params[6];
  const std::vector<float>* g[6];
  std::vector<float>* ms[6];
  std::vector<float>* vs[6];
  int k = 0;
  model->ForEachGroup([&](std::vector<float>& p, int) { params[k++] = &p; });
  k = 0;
  grads.ForEachGroup([&](const std::vector<float>& p, int) { g[k++] = &p; });
  k = 0;
  m.ForEachGroup([&](std::vector<float>& p, int) { ms[k++] = &p; });
  k = 0;
  v.ForEachGroup([&](std::vector<float>& p, int) { vs[k++] = &p; });
  for (int group = 0; group < 6; ++group) {
    if (g[group]->empty() && !params[group]->empty()) continue;  // frozen this step (moments kept)
    const float step_size = float(lr[group] / bc1);
    const float inv_bc2 = float(1.0 / std::sqrt(bc2));
    float* p = params[group]->data();
    const float* gr = g[group]->data();
    float* mm = ms[group]->data();
    float* vv = vs[group]->data();
    ParallelFor(params[group]->size(), [&](std::size_t begin, std::size_t end) {
      for (std::size_t i = begin; i < end; ++i) {
        mm[i] = b1 * mm[i] + (1.0f - b1) * gr[i];
        vv[i] = b2 * vv[i] + (1.0f - b2) * gr[i] * gr[i];
        p[i] -= step_size * mm[i] / (std::sqrt(vv[i]) * inv_bc2 + eps);
      }
    }, 1 << 14);
  }
}

}  // namespace mavis
