// Tile-based forward and backward rasteriser of 3D Gaussians (Kerbl et al. 2023) for the CPU.
#pragma once

#include <cstdint>
#include <vector>

#include "core/rigid3.h"
#include "splatting/gaussians.h"

namespace mavis {

inline constexpr int kTileSize = 16;
inline constexpr int kTilePixels = kTileSize * kTileSize;

// A pinhole view; pixel centres sit at integer coordinates (OpenCV convention).
struct RasterCamera {
  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  Rigid3d cam_from_world;
  double near = 0.1;  // Gaussians closer than this (metres along z) are culled
};

// What the forward pass keeps for the backward pass. Reused across iterations: buffers only
// grow, so a steady training loop does not allocate.
template <typename T>
struct RasterState {
  using Index = std::conditional_t<sizeof(T) == 4, std::int32_t, std::int64_t>;  // lane width of T
  int width = 0, height = 0, tiles_x = 0, tiles_y = 0, sh_degree = 0;
  T bg[3] = {0, 0, 0};
  // Per Gaussian.
  std::vector<T> cam_points;  // 3N camera-frame centres
  std::vector<T> mean2d;      // 2N pixel coordinates
  std::vector<T> conic;       // 3N inverse 2D covariance (a, b, c) of -0.5 (a dx² + 2b dx dy + c dy²)
  std::vector<T> rgb;         // 3N view-dependent colour
  std::vector<T> opacity;     // N sigmoid(logit)
  std::vector<int> radius;    // N pixels, 0 when culled
  std::vector<T> extent;      // 2N half-width, half-height (pixels) of the box outside which alpha < 1/255
  std::vector<std::int32_t> rect;     // 4N tile range [x0, x1) x [y0, y1)
  std::vector<std::uint8_t> clamped;  // 3N colour channel clamped at 0
  std::vector<T> depth;
  // Binning: visible Gaussians by depth, pairs numbered per Gaussian, lists per tile.
  std::vector<std::uint32_t> order;
  std::vector<std::uint32_t> pair_offset;  // N + 1
  std::vector<std::uint32_t> tile_start;   // tiles + 1
  std::vector<std::uint32_t> tile_cursor;
  std::vector<std::uint32_t> tile_gauss;   // pairs: Gaussian of each list entry
  std::vector<std::uint32_t> tile_pair;    // pairs: its pair number
  // Per pixel.
  std::vector<T> final_t;
  std::vector<Index> n_contrib;
  // Backward: 9 partials per pair (mean2d 2, conic 3, opacity 1, rgb 3), summed per Gaussian in
  // pair order so the result does not depend on the thread schedule.
  std::vector<T> pair_grads;
  std::vector<T> grad_mean2d;  // 2N dL/dmean2d in pixels, for densification
  std::vector<T> pose_grads;   // 6N per-Gaussian dL/dpose terms, summed in index order (when asked)

  std::size_t NumPairs() const { return tile_gauss.size(); }
  std::size_t NumVisible() const { return order.size(); }
};

// Renders `image` (planar, 3 x height x width, values in [0, 1] for sane models).
template <typename T>
void RasterizeForward(const GaussiansT<T>& model, const RasterCamera& camera, int sh_degree, const T bg[3],
                      RasterState<T>* state, T* image);

// Adds dL/dparameters to `grads` (same size as model; grads->sh_rest may be empty to skip the
// higher-order SH) for dL/dimage (planar like image); fills state->grad_mean2d. Must follow
// RasterizeForward with the same model and camera. With `dl_dpose`, also writes the gradient
// with respect to a left perturbation of the camera, cam_from_world <- Exp(xi) cam_from_world,
// xi = (translation, rotation vector) in the camera frame (see PoseExp).
template <typename T>
void RasterizeBackward(const GaussiansT<T>& model, const RasterCamera& camera, const T* dl_dimage,
                       RasterState<T>* state, GaussiansT<T>* grads, T dl_dpose[6] = nullptr);

// Exp(xi) of se(3) as used by RasterizeBackward's pose gradient: rotation exp(omega^), translation rho
// (a first-order-exact retraction, enough for small corrections).
Rigid3d PoseExp(const double xi[6]);

}  // namespace mavis
