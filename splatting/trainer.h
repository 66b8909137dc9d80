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
#include <opencv2/core.hpp>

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
  // Held-out views by name (image file stem, as in renders/ and metrics.json); when given they
  // replace both test_every and a view set's own split. Empty: not used.
  std::vector<std::string> test_views;
  int checkpoint_every = 1000;       // iterations between checkpoints (0: only at the end)
  int halt_after = 0;                // stop after this many iterations with a checkpoint, as if interrupted (0: never)
  bool resume = false;               // continue from out_dir/checkpoint.bin
  bool write_renders = true;         // renders of the test views: render | truth | error map
  // curve.csv: the training loss and PSNR averaged over each curve_every iterations (0: none),
  // and the held-out PSNR every curve_test_every iterations (0: only at the end; one render per
  // held-out view each time).
  int curve_every = 10;
  int curve_test_every = 500;
  double near = 0.1;                 // near plane in metres
  // Progressive resolution: train at 1/2^resolution_levels of the image size first, halving the
  // factor at equal steps until `resolution_until` of the run, then at full size (0 levels: off).
  int resolution_levels = 2;
  double resolution_until = 0.5;
  int sh_rest_every = 4;             // step the higher-order SH every N iterations (others skip their backward and Adam)
  // Views whose gradients are averaged into one Adam step (1: a step per view). densify_every,
  // opacity_reset_every, checkpoint_every and halt_after must be multiples of it.
  int batch_views = 1;
  // Per-training-view pose correction (Adam on a left se(3) perturbation of each view's pose).
  bool optimize_poses = false;
  int pose_from = 500;               // start correcting poses at this iteration (the model must exist first)
  double lr_pose_translation = 1e-3; // times the scene extent, per step of a view, decaying to a tenth over the run
  double lr_pose_rotation = 1e-3;    // radians per step of a view, likewise
  // Test-pose alignment at evaluation (model frozen): Adam steps per held-out view, at
  // 1/align_downscale of its size; metrics then carry both the plain and the aligned figures.
  int align_steps = 0;
  int align_downscale = 2;
  double align_lr_translation = 2e-3;  // times the scene extent, decaying linearly to a tenth
  double align_lr_rotation = 2e-3;     // radians, likewise

  void Check() const;  // throws InputError naming the field
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(SplatOptions, iterations, sh_degree, sh_degree_every, lr_position,
                                                lr_position_final, lr_sh_dc, lr_sh_rest, lr_opacity, lr_scale,
                                                lr_rotation, lambda_dssim, densify_from, densify_until, densify_every,
                                                densify_grad_threshold, percent_dense, min_opacity, opacity_reset_every,
                                                max_gaussians, background, random_init, seed, test_every, test_views,
                                                checkpoint_every, halt_after, resume, write_renders, curve_every, curve_test_every, near,
                                                resolution_levels, resolution_until, sh_rest_every, batch_views, optimize_poses,
                                                pose_from, lr_pose_translation, lr_pose_rotation, align_steps,
                                                align_downscale, align_lr_translation, align_lr_rotation)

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
  std::vector<int> test;  // the data's own held-out views (a view set's split); see HeldOutViews
  std::vector<Eigen::Vector3f> points;  // initialisation points (world), may be empty
  std::vector<Eigen::Vector3f> colors;  // their colours in [0, 1], empty or one per point
  std::string points_source;            // where the points came from (log and metrics.json), empty: none
};

// Indices of the held-out views: those named in options.test_views when given (InputError naming
// every unknown name), else the data's own split (a view set's), else every
// options.test_every-th view (none when the data has a single view).
std::vector<int> HeldOutViews(const SplatOptions& options, const TrainingData& data);

// Trains, writes out_dir/{model.ply, metrics.json, checkpoint.bin, renders/} and returns the
// metrics (psnr, ssim, gaussians, iterations, seconds, test_views, peak_memory_mb, ...).
nlohmann::json TrainSplat(const SplatOptions& options, const TrainingData& data, const std::filesystem::path& out_dir);

// PSNR and SSIM of `model` on `views` (full frame and, where masks exist, inside them); writes
// render_dir/<view>.png when render_dir is not empty: the render beside the view's image, through
// RenderToBgr8 (the one way every command writes a render). `cam_from_world`, when given, replaces
// the views' poses (one per view, e.g. from AlignTestPoses).
nlohmann::json EvaluateSplat(const Gaussians& model, const std::vector<const TrainingView*>& views, int sh_degree,
                             const std::array<double, 3>& background, const std::filesystem::path& render_dir,
                             const std::vector<Rigid3d>* cam_from_world = nullptr);

// Test-pose alignment with the model frozen: options.align_steps Adam steps on a 6-DoF correction
// of each view's pose minimising the training loss at 1/options.align_downscale of its size.
// Returns the refined cam_from_world per view.
std::vector<Rigid3d> AlignTestPoses(const Gaussians& model, const std::vector<const TrainingView*>& views,
                                    const SplatOptions& options, double extent);

// Planar RGB in [0, 1] (width x height) as an 8-bit BGR image, each value clamped and rounded once.
cv::Mat RenderToBgr8(const std::vector<float>& planar, int width, int height);
// Where a render and its truth (both planar RGB) differ, as a colour map: the third panel of renders/.
cv::Mat ErrorMapToBgr8(const std::vector<float>& render, const std::vector<float>& truth, int width, int height);

// The camera and image of a view at 1/factor of its size (factor-by-factor box average,
// intrinsics scaled about pixel centres).
RasterCamera DownscaleCamera(const RasterCamera& camera, int factor);
void DownscaleImage(const std::vector<float>& image, int width, int height, int factor, std::vector<float>* out);

// Downscale factor of progressive resolution at iteration `it` (1-based) for a width x height view.
int ResolutionFactor(const SplatOptions& options, int it, int width, int height);

// Initial Gaussians: one per point (scale from the 3 nearest neighbours, opacity 0.1), or
// `count` random ones inside the region the cameras look at.
Gaussians InitGaussians(const TrainingData& data, int count, std::uint64_t seed);

// Radius of the camera centres around their mean, times 1.1, as the reference's scene extent.
double SceneExtent(const std::vector<TrainingView>& views);

}  // namespace mavis
