// VGICP (Koide et al. 2021, "Voxelized GICP for fast and accurate 3D point cloud registration")
// with the paper's weighting: a scan registered distribution-to-distribution against the prior
// map's voxel distributions (mean, covariance per voxel), cost Σ dᵀ Ω d with d = T p − μ and
// Ω = w (C + λI)⁻¹ / ‖(C + λI)⁻¹‖_F, C = Σ_voxel + R Σ_p Rᵀ (the fused covariance; Σ_p from the
// point's k nearest scan neighbours). Levenberg–Marquardt on SE(3) in the ESKF's (δθ, δp)
// coordinates, parallel and deterministic. docs/localization.md, section VGICP.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "core/rigid3.h"
#include "core/voxel.h"
#include "flight/localization/eskf.h"

namespace mavis {

enum class VgicpMetric {
  kDistribution,  // the paper's / VGICP's Ω above
  kPointToPlane,  // Ω = n nᵀ, n the normal of the voxel's distribution (its λ → 0 limit); no scan covariances
};

struct VgicpOptions {
  // m, edge of a target voxel. Larger widens the capture range but biases the result at edges and
  // corners (mixed distributions): 0.3 / 0.4 / 1.0 m give 2 / 4 / 20 mm in the synthetic room test.
  double voxel_size = 0.4;
  int min_voxel_points = 6;     // map points a voxel needs for its distribution (fewer: the voxel is dropped)
  double lambda = 1e-4;         // m², the paper's λ added to C before inversion (1 cm in σ)
  double weight = 1.0;          // the paper's w, the same for every correspondence
  int num_neighbors = 10;       // k of each scan point's covariance (the point itself included)
  double neighbor_radius = 0.5; // m, neighbours are searched this far; fewer than 4 within it: the point is not used
  // A point is matched to the nearest voxel mean (the paper) among its own voxel (1) or also its six face
  // neighbours (7: a wider capture range, as Koide's DIRECT7, but one pair per point).
  int correspondence_voxels = 7;
  VgicpMetric metric = VgicpMetric::kDistribution;
  int max_iterations = 30;      // accepted Levenberg–Marquardt steps
  double translation_tolerance = 5e-4;  // m: a step below both tolerances ends the iteration (converged)
  double rotation_tolerance_deg = 0.01; // degrees
  // 0: the process budget (core/parallel.h NumThreads()); 1: serial; N: at most N threads.
  // The result does not depend on it (sums per fixed chunk of points, added in chunk order).
  int num_threads = 0;
  void Check() const;           // throws InputError naming the field
};

// The target: the map's points voxelised once into distributions, looked up by voxel index.
class VgicpTargetMap {
 public:
  VgicpTargetMap(const std::vector<Eigen::Vector3f>& points_in_world, const VgicpOptions& options = {});

  const VgicpOptions& options() const { return options_; }
  std::size_t num_voxels() const { return means_.size(); }
  // Distribution of the voxel holding `index`, or -1.
  int Find(const Eigen::Vector3i& index) const { return table_.Find(index); }
  const Eigen::Vector3d& mean(int voxel) const { return means_[voxel]; }
  const Eigen::Matrix3d& covariance(int voxel) const { return covariances_[voxel]; }
  const Eigen::Vector3d& normal(int voxel) const { return normals_[voxel]; }
  // The distributions of the voxel's six face neighbours (+x, −x, +y, −y, +z, −z), -1 where none.
  const std::int32_t* face_neighbors(int voxel) const { return &face_neighbors_[6 * static_cast<std::size_t>(voxel)]; }

 private:
  VgicpOptions options_;
  VoxelTable table_;
  std::vector<Eigen::Vector3d> means_, normals_;  // structure of arrays, one entry per voxel
  std::vector<Eigen::Matrix3d> covariances_;
  std::vector<std::int32_t> face_neighbors_;
};

struct VgicpResult {
  Rigid3d target_from_source;
  int iterations = 0;          // accepted steps
  bool converged = false;      // the next step fell below both tolerances within max_iterations
  double inlier_ratio = 0.0;   // source points with a voxel correspondence at the result (fitness)
  int correspondences = 0;     // matched points at the result (one voxel each)
  double final_error = 0.0;    // mean dᵀΩd over those pairs, m² (for Ω normalised, ≈ a squared plane distance)
};

// Registers `source_points` (a thinned scan, in its own frame) to the map, starting from
// `initial_guess` (target_from_source). The options are the map's.
VgicpResult Register(const VgicpTargetMap& target, const std::vector<Eigen::Vector3f>& source_points,
                     const Rigid3d& initial_guess);

// One residual r = T p − μ and its Jacobian ∂r/∂δ for T ⊕ δ = (R·Exp(δθ), t + δp), δ = (δθ, δp):
// J = [−R[p]×, I]. Exposed for the finite-difference test; Register uses it for every pair.
Eigen::Vector3d VgicpResidual(const Eigen::Vector3d& mean, const Rigid3d& target_from_source,
                              const Eigen::Vector3d& point, Eigen::Matrix<double, 3, 6>* jacobian);

}  // namespace mavis
