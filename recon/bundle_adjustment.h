// Bundle adjustment with Ceres on SuiteSparse: reprojection residuals under a robust loss,
// a weak prior per pose (scale and gauge come from the flight), optional intrinsics.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "recon/reconstruction.h"

namespace mavis {

struct BundleAdjustmentOptions {
  std::string loss = "huber";               // "huber", "cauchy" or "none"
  double loss_scale = 1.0;                  // px where the robust loss starts to bend
  double prior_position_sigma = 0.05;       // m, RMS error of a poses.tum position (all axes)
  double prior_rotation_sigma_deg = 1.0;    // deg, RMS error of a poses.tum rotation
  bool refine_focal = false;
  bool refine_principal_point = false;
  bool refine_distortion = false;           // only the coefficients the camera model has
  // "auto": sparse_schur up to `auto_iterative_images` adjusted images, iterative_schur above
  // (docs/recon.md, "Scaling"); or "sparse_schur", "sparse_normal_cholesky" (both SuiteSparse),
  // "iterative_schur" (conjugate gradients on the implicit Schur complement).
  std::string linear_solver = "auto";
  std::string preconditioner = "schur_jacobi";  // of iterative_schur: "schur_jacobi" or "cluster_jacobi"
  int auto_iterative_images = 200;
  int max_iterations = 50;
  double function_tolerance = 1e-6;
  // Stop once an accepted step moves no camera centre by more than this share of
  // prior_position_sigma and no rotation by more than this share of prior_rotation_sigma_deg
  // (0: only Ceres' own tolerances and max_iterations; not applied when intrinsics are refined).
  double pose_tolerance = 1e-3;
  // Ceres threads (0: the process's --threads). With more than one, Ceres sums the cost and
  // fills the reduced camera system in thread-schedule order, so poses differ from run to run in
  // their last bits; with one, refine repeats bit for bit at any --threads (docs/recon.md).
  int num_threads = 1;
  void Check() const;  // throws InputError naming the field
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(BundleAdjustmentOptions, loss, loss_scale, prior_position_sigma,
                                                prior_rotation_sigma_deg, refine_focal, refine_principal_point,
                                                refine_distortion, linear_solver, preconditioner,
                                                auto_iterative_images, max_iterations, function_tolerance,
                                                pose_tolerance, num_threads)

// The linear solver BundleAdjust uses for `images` adjusted images ("auto" resolved).
std::string ChooseLinearSolver(const BundleAdjustmentOptions& options, int images);

struct BundleAdjustmentSummary {
  bool usable = false;  // Ceres ended with a usable solution
  int iterations = 0;
  int images = 0;
  int points = 0;
  int residuals = 0;
  double initial_cost = 0.0;
  double final_cost = 0.0;
  double seconds = 0.0;
  std::string solver;         // the linear solver used (with its preconditioner)
  int linear_iterations = 0;  // conjugate-gradient steps over all iterations (iterative_schur)
  std::string termination;    // why Ceres stopped: convergence, no_convergence (iteration cap), failure
  std::string report;  // Ceres' brief report
  nlohmann::json ToJson() const;
};

// Adjusts every non-excluded image with observations, every triangulated point (with
// `use_points`, only those it marks) and, when asked, the camera. Excluded images and other
// points are left as they are.
BundleAdjustmentSummary BundleAdjust(const BundleAdjustmentOptions& options, Reconstruction& reconstruction,
                                     const std::vector<char>* use_points = nullptr);

struct ReprojectionStats {
  int observations = 0;
  double mean = 0.0, median = 0.0, p95 = 0.0, max = 0.0;  // px
  std::vector<double> per_image_mean;                     // px; NaN without observations
  std::vector<int> per_image_count;
  std::vector<double> errors;                             // px, every observation's, ascending
  nlohmann::json ToJson() const;  // without the lists
};
ReprojectionStats ComputeReprojectionStats(const Reconstruction& reconstruction);

// Drops inliers above `max_error` px and points left with fewer than two; returns the number
// of observations dropped.
int FilterObservations(Reconstruction& reconstruction, double max_error);

}  // namespace mavis
