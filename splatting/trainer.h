// 3DGS training of one scene on the CPU: options, training views, the loop, evaluation.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "splatting/gaussians.h"
#include "splatting/rasterizer.h"

namespace mavis {

struct SplatOptions {
  int iterations = 7000;             // optimisation steps (the reference's short schedule; 30000 for full)
  int sh_degree = 3;                 // highest SH degree
  int sh_degree_every = 1000;        // raise the active SH degree every this many iterations
  double lr_position = 1.6e-4;       // times the scene extent, decays exponentially to ...
  double lr_position_final = 1.6e-6; // ... this at the last iteration
  double lr_sh_dc = 2.5e-3;
  double lr_sh_rest = 2.5e-3 / 20;
  double lr_opacity = 0.05;
  double lr_scale = 5e-3;
  double lr_rotation = 1e-3;
  double lambda_dssim = 0.2;         // loss = (1 - l) L1 + l (1 - SSIM)
  int densify_from = 500;            // densify from this iteration ...
  int densify_until = 15000;         // ... until this one ...
  int densify_every = 100;           // ... every this many
  double densify_grad_threshold = 2e-4;
  double percent_dense = 0.01;
  double min_opacity = 0.005;
  int opacity_reset_every = 3000;    // 0 disables; skipped within a third of an interval of the end
  std::int64_t max_gaussians = 1000000;  // cap on the model size (0 = none)
  std::array<double, 3> background = {0.0, 0.0, 0.0};
  int random_init = 20000;           // Gaussians of the random initialisation (when no points are given)
  std::uint64_t seed = 0;
  int test_every = 8;                // every 8th view is held out (0: none)
  int checkpoint_every = 1000;       // iterations between checkpoints (0: only at the end)
  int halt_after = 0;                // stop after this many iterations with a checkpoint, as if interrupted (0: never)
  bool resume = false;               // continue from out_dir/checkpoint.bin
  bool write_renders = true;         // renders of the test views beside ground truth
  double near = 0.1;                 // near plane in metres

  void Check() const;  // throws InputError naming the field
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(SplatOptions, iterations, sh_degree, sh_degree_every, lr_position,
                                                lr_position_final, lr_sh_dc, lr_sh_rest, lr_opacity, lr_scale,
                                                lr_rotation, lambda_dssim, densify_from, densify_until, densify_every,
                                                densify_grad_threshold, percent_dense, min_opacity, opacity_reset_every,
                                                max_gaussians, background, random_init, seed, test_every,
                                                checkpoint_every, halt_after, resume, write_renders, near)

// One posed image. Images are loaded on demand so memory does not grow with the number of views.
struct TrainingView {
  std::string name;
  RasterCamera camera;  // pinhole at training resolution
  // Writes the image, planar RGB in [0, 1], camera.width x camera.height.
  std::function<void(std::vector<float>*)> load_image;
  // Writes the instance mask (nonzero inside, width x height); unset when there is none.
  std::function<void(std::vector<unsigned char>*)> load_mask;
};

struct TrainingData {
  std::vector<TrainingView> views;
  std::vector<int> test;  // held-out view indices; empty: every options.test_every-th view
  std::vector<Eigen::Vector3f> points;  // initialisation points (world), may be empty
  std::vector<Eigen::Vector3f> colors;  // their colours in [0, 1], empty or one per point
};

// Trains, writes out_dir/{model.ply, metrics.json, checkpoint.bin, renders/} and returns the
// metrics (psnr, ssim, gaussians, iterations, seconds, test_views, peak_memory_mb, ...).
nlohmann::json TrainSplat(const SplatOptions& options, const TrainingData& data, const std::filesystem::path& out_dir);

// PSNR and SSIM of `model` on `views` (full frame and, where masks exist, inside them); writes
// side-by-side renders to render_dir when it is not empty.
nlohmann::json EvaluateSplat(const Gaussians& model, const std::vector<const TrainingView*>& views, int sh_degree,
                             const std::array<double, 3>& background, const std::filesystem::path& render_dir);

// Initial Gaussians: one per point (scale from the 3 nearest neighbours, opacity 0.1), or
// `count` random ones inside the region the cameras look at.
Gaussians InitGaussians(const TrainingData& data, int count, std::uint64_t seed);

// Radius of the camera centres around their mean, times 1.1, as the reference's scene extent.
double SceneExtent(const std::vector<TrainingView>& views);

}  // namespace mavis
