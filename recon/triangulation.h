// Multi-view triangulation of tracks: DLT on undistorted rays, Gauss-Newton refinement,
// angle, depth and reprojection checks.
#pragma once

#include <optional>
#include <vector>

#include <nlohmann/json.hpp>

#include "recon/reconstruction.h"

namespace mavis {

struct TriangulationOptions {
  double min_angle_deg = 2.0;           // widest angle between two rays of a point must reach this
  double max_reprojection_error = 2.0;  // px; worse observations are dropped, one at a time
  int min_track_length = 2;             // inliers a point needs
  int refine_iterations = 8;            // Gauss-Newton steps after the DLT
  void Check() const;                   // throws InputError naming the field
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(TriangulationOptions, min_angle_deg, max_reprojection_error,
                                                min_track_length, refine_iterations)

// Linear (DLT) point from normalised rays (x/z, y/z) seen by cam_from_world; nullopt when
// the system is degenerate (parallel rays, fewer than two views).
std::optional<Eigen::Vector3d> TriangulateDlt(const std::vector<Rigid3d>& cam_from_world,
                                              const std::vector<Eigen::Vector2d>& rays);

// Gauss-Newton refinement of `x` minimising the normalised-plane reprojection error.
Eigen::Vector3d RefinePoint(const std::vector<Rigid3d>& cam_from_world, const std::vector<Eigen::Vector2d>& rays,
                            const Eigen::Vector3d& x, int iterations);

// Triangulates `point` from point.track with the current poses, skipping excluded images;
// fills xyz, inliers, error and triangulated. Returns triangulated.
bool TriangulateTrack(const TriangulationOptions& options, const Reconstruction& reconstruction, Point3D& point);

struct TriangulationStats {
  int attempted = 0;
  int triangulated = 0;
  int too_few_views = 0;
  int small_angle = 0;
  int large_error = 0;
  nlohmann::json ToJson() const;
};

// Every point of the reconstruction, in parallel.
TriangulationStats TriangulatePoints(const TriangulationOptions& options, Reconstruction& reconstruction);

}  // namespace mavis
