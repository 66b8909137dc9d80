#include "splatting/density.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include <Eigen/Geometry>
#include <spdlog/spdlog.h>

namespace mavis {
namespace {
float Sigmoid(float x) { return 1.0f / (1.0f + std::exp(-x)); }
float Logit(float p) { return std::log(p / (1.0f - p)); }
}  // namespace

void DensityStats::Reset(std::size_t n) {
  grad_accum.assign(n, 0.0f);
  count.assign(n, 0.0f);
  max_radius.assign(n, 0.0f);
}

void DensityStats::Add(const RasterState<float>& s) {
  // The reference thresholds the gradient with respect to NDC coordinates: pixels * (size / 2).
  const float hx = 0.5f * s.width, hy = 0.5f * s.height;
  for (std::uint32_t i : s.order) {
    const float gx = s.grad_mean2d[2 * i] * hx, gy = s.grad_mean2d[2 * i + 1] * hy;
    grad_accum[i] += std::sqrt(gx * gx + gy * gy);
    count[i] += 1.0f;
    max_radius[i] = std::max(max_radius[i], float(s.radius[i]));
  }
}

DensifyResult DensifyAndPrune(const DensityOptions& o, double extent, bool prune_large, std::mt19937_64* rng,
                              Gaussians* model, Adam* adam, DensityStats* stats) {
  DensifyResult result;
  const std::size_t n = model->size();
  auto max_scale = [&](std::size_t i) {
    const float* s = &model->log_scales[3 * i];
    return std::exp(std::max({s[0], s[1], s[2]}));
  };
  std::vector<float> grad(n);
  std::vector<std::size_t> candidates;
  for (std::size_t i = 0; i < n; ++i) {
    grad[i] = stats->count[i] > 0 ? stats->grad_accum[i] / stats->count[i] : 0.0f;
    if (grad[i] >= o.grad_threshold) candidates.push_back(i);
  }
  if (o.max_gaussians > 0) {
    const std::size_t budget = o.max_gaussians > n ? o.max_gaussians - n : 0;
    if (candidates.size() > budget) {
      std::stable_sort(candidates.begin(), candidates.end(), [&](std::size_t a, std::size_t b) { return grad[a] > grad[b]; });
      result.capped = candidates.size() - budget;
      candidates.resize(budget);
      std::sort(candidates.begin(), candidates.end());
    }
  }
  std::vector<char> keep(n, 1);
  std::normal_distribution<float> normal(0.0f, 1.0f);
  for (std::size_t i : candidates) {
    if (max_scale(i) <= o.percent_dense * extent) {
      model->Append(*model, i);
      ++result.cloned;
      continue;
    }
    // Split: two samples from the Gaussian itself, each 1.6 times smaller.
    const float* q = &model->rotations[4 * i];
    const Eigen::Matrix3f r = Eigen::Quaternionf(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix();
    for (int copy = 0; copy < 2; ++copy) {
      model->Append(*model, i);
      const std::size_t j = model->size() - 1;
      Eigen::Vector3f sample;
      for (int k = 0; k < 3; ++k) sample[k] = normal(*rng) * std::exp(model->log_scales[3 * i + k]);
      const Eigen::Vector3f offset = r * sample;
      for (int k = 0; k < 3; ++k) {
        model->means[3 * j + k] += offset[k];
        model->log_scales[3 * j + k] -= std::log(1.6f);
      }
    }
    keep[i] = 0;
    ++result.split;
  }
  const std::size_t total = model->size();
  keep.resize(total, 1);
  adam->m.Resize(total), adam->v.Resize(total);
  std::vector<char> after_prune = keep;
  for (std::size_t i = 0; i < total; ++i) {
    bool prune = Sigmoid(model->opacities[i]) < o.min_opacity;
    if (prune_large) {
      const float radius = i < n ? stats->max_radius[i] : 0.0f;
      prune = prune || radius > o.max_screen_size || max_scale(i) > o.max_world_size * extent;
    }
    if (prune && after_prune[i]) after_prune[i] = 0, ++result.pruned;
  }
  if (std::find(after_prune.begin(), after_prune.end(), char(1)) == after_prune.end()) {
    spdlog::warn("pruning would remove every Gaussian; keeping them this time");
    result.pruned = 0;
  } else {
    keep = std::move(after_prune);
  }
  model->Filter(keep);
  adam->m.Filter(keep);
  adam->v.Filter(keep);
  stats->Reset(model->size());
  return result;
}

void ResetOpacity(float value, Gaussians* model, Adam* adam) {
  const float cap = Logit(value);
  for (float& x : model->opacities) x = std::min(x, cap);
  std::fill(adam->m.opacities.begin(), adam->m.opacities.end(), 0.0f);
  std::fill(adam->v.opacities.begin(), adam->v.opacities.end(), 0.0f);
}

}  // namespace mavis
