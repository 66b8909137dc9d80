// The prior map for scan-to-map registration: a voxel hash of the map's local Gaussians (mean,
// covariance → plane normal), DESIGN.md's VGICP reduced to its planar limit, point-to-plane.
#pragma once

#include <cstdint>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

#include "core/rigid3.h"
#include "flight/localization/eskf.h"

namespace mavis {

struct PlaneMapOptions {
  // Edge of a map voxel, m. Smaller fits the geometry closer (0.3: 3.5 mm aligned APE on the
  // exact mesh of `small`), larger averages a drifted survey map's doubled walls (docs/localization.md).
  double voxel = 0.4;
  int min_points = 8;          // map points a voxel needs to fit its plane
  double max_planarity = 0.05; // λ_min/λ_mid of the voxel's covariance above this: an edge, corner or clutter, not used
  // Outlier gate on |r|, m: the filter uses the wide one while uncertain (the initial error) and
  // narrows it to the tight one as it converges; at 0.3 m, matches with the wrong surface bias z by ~5 mm.
  double max_residual = 0.3;
  double min_residual = 0.1;
  void Check() const;          // throws InputError naming the field
};

class PlaneMap {
 public:
  PlaneMap(const std::vector<Eigen::Vector3f>& points_in_world, const PlaneMapOptions& options = {});

  const PlaneMapOptions& options() const { return options_; }
  std::size_t num_planes() const { return means_.size(); }
  std::size_t num_points() const { return num_points_; }

  // Point-to-plane residuals r = n·(world_from_body·p − μ) of every point matched to a planar
  // voxel (its own or a face neighbour, the nearest mean within one voxel) with |r| ≤ gate, and
  // their Jacobians in the ESKF's (δθ, δp) error coordinates. Parallel, deterministic.
  MeasurementSystem Linearize(const std::vector<Eigen::Vector3d>& points_in_body, const Rigid3d& world_from_body,
                              double gate) const;

 private:
  std::uint64_t Key(const Eigen::Vector3d& p) const;

  PlaneMapOptions options_;
  std::size_t num_points_ = 0;
  std::unordered_map<std::uint64_t, std::uint32_t> index_;  // voxel key → plane
  std::vector<Eigen::Vector3d> means_, normals_;
};

}  // namespace mavis
