// The retriangulate-and-filter loop around bundle adjustment, with the safety net that leaves
// a frame at its prior when it has too little support or would move beyond the prior's tolerance.
#pragma once

#include <vector>

#include <nlohmann/json.hpp>

#include "recon/bundle_adjustment.h"
#include "recon/triangulation.h"

namespace mavis {

struct PoseRefinementOptions {
  TriangulationOptions triangulation;  // its max_reprojection_error is the final filter
  BundleAdjustmentOptions bundle_adjustment;
  double min_depth = 0.5;        // m, nearest scene depth; scales the first, prior-driven error gate
  double gate_shrink = 0.25;     // each round multiplies the error gate by this down to the final one
  // The first gate is at most this many median residuals: the few outliers beyond it (mismatches
  // the prior-driven gate lets in) would drag the adjustment along its weak, gauge-like directions.
  double median_gate_factor = 4.0;
  int min_observations = 20;     // inlier observations a frame needs to be refined
  double min_observation_fraction = 0.1;  // ... and at least this share of the median frame's
  double tolerance_sigmas = 4.0; // a frame moving further from its prior than this many sigmas is reverted
  // The adjustment uses the points with the longest tracks until every image has this many
  // observations (0: every point). Frames carry ~2500 each, about the same at any frame rate, and
  // the poses are limited by the priors' gauge long before by those; the other points are
  // retriangulated with the final poses.
  int max_observations_per_image = 800;
  void Check() const;
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(PoseRefinementOptions, triangulation, bundle_adjustment, min_depth,
                                                gate_shrink, median_gate_factor, min_observations,
                                                min_observation_fraction, tolerance_sigmas,
                                                max_observations_per_image)

// The points the adjustment uses (1) among the triangulated ones:
// longest tracks first, each taken while one of its images has fewer than `per_image`
// observations (0: every triangulated point).
std::vector<char> SelectAdjustedPoints(const Reconstruction& reconstruction, int per_image);

struct PoseRefinementResult {
  std::vector<BundleAdjustmentSummary> rounds;
  TriangulationStats triangulation;  // of the last retriangulation
  ReprojectionStats reprojection;    // after the last round
  ReprojectionStats reprojection_prior;  // before: round 0's points, triangulated at the prior poses
  int refined = 0;
  int unrefined = 0;
  nlohmann::json ToJson() const;
};

// First reprojection gate in pixels: what the prior pose errors can explain.
double PriorPixelGate(const PoseRefinementOptions& options, const Camera& camera);

// Refines every image of `reconstruction` from its prior (cam_from_world is reset to it);
// images left at their prior get refined = false and a reason.
PoseRefinementResult RefinePoses(const PoseRefinementOptions& options, Reconstruction& reconstruction);

}  // namespace mavis
