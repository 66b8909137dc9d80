// Adaptive density control of 3DGS: clone small and split large Gaussians with large view-space
// gradients, prune transparent and oversized ones, reset opacities.
#pragma once

#include <cstddef>
#include <random>
#include <vector>

#include "splatting/adam.h"
#include "splatting/gaussians.h"
#include "splatting/rasterizer.h"

namespace mavis {

struct DensityOptions {
  double grad_threshold = 2e-4;  // mean NDC-space positional gradient norm that triggers densification
  double percent_dense = 0.01;   // clone when the largest scale <= this times the scene extent, else split
  double min_opacity = 0.005;    // prune below this opacity
  double max_screen_size = 20;   // prune when the 2D radius exceeded this (pixels), once enabled
  double max_world_size = 0.1;   // ... or the largest scale exceeds this times the extent
  std::size_t max_gaussians = 0; // cap; candidates with the highest gradient win when reached (0 = none)
};

// Per-Gaussian statistics collected between densification steps.
struct DensityStats {
  std::vector<float> grad_accum, count, max_radius;
  void Reset(std::size_t n);
  // Adds the view-space gradient of the visible Gaussians of one rendered view.
  void Add(const RasterState<float>& state);
};

struct DensifyResult {
  std::size_t cloned = 0, split = 0, pruned = 0, capped = 0;  // capped: candidates dropped by the cap
};

// `prune_large`: also prune by screen and world size (the reference enables it after the first
// opacity reset). Keeps the Adam moments aligned with the model; new Gaussians start at zero.
DensifyResult DensifyAndPrune(const DensityOptions& options, double extent, bool prune_large, std::mt19937_64* rng,
                              Gaussians* model, Adam* adam, DensityStats* stats);

// Opacities down to at most `value` and their Adam moments cleared.
void ResetOpacity(float value, Gaussians* model, Adam* adam);

}  // namespace mavis
