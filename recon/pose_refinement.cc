#include "recon/pose_refinement.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/error.h"

namespace mavis {

void PoseRefinementOptions::Check() const {
  triangulation.Check();
  bundle_adjustment.Check();
  MAVIS_CHECK_INPUT(min_depth > 0, "refine.min_depth: {} must be positive", min_depth);
  MAVIS_CHECK_INPUT(gate_shrink > 0 && gate_shrink < 1, "refine.gate_shrink: {} is not in (0, 1)", gate_shrink);
  MAVIS_CHECK_INPUT(median_gate_factor > 1, "refine.median_gate_factor: {} must exceed 1", median_gate_factor);
  MAVIS_CHECK_INPUT(min_observations >= 3, "refine.min_observations: {} must be at least 3", min_observations);
  MAVIS_CHECK_INPUT(min_observation_fraction >= 0 && min_observation_fraction < 1,
                    "refine.min_observation_fraction: {} is not in [0, 1)", min_observation_fraction);
  MAVIS_CHECK_INPUT(tolerance_sigmas > 0, "refine.tolerance_sigmas: {} must be positive", tolerance_sigmas);
  MAVIS_CHECK_INPUT(max_observations_per_image >= 0, "refine.max_observations_per_image: {} must not be negative",
                    max_observations_per_image);
}

nlohmann::json PoseRefinementResult::ToJson() const {
  nlohmann::json r = nlohmann::json::array();
  for (const BundleAdjustmentSummary& s : rounds) r.push_back(s.ToJson());
  return {{"rounds", r},
          {"triangulation", triangulation.ToJson()},
          {"reprojection", reprojection.ToJson()},
          {"reprojection_prior", reprojection_prior.ToJson()},
          {"refined", refined},
          {"unrefined", unrefined}};
}

double PriorPixelGate(const PoseRefinementOptions& o, const Camera& camera) {
  const double f = std::max(camera.fx(), camera.fy());
  const double rot = o.bundle_adjustment.prior_rotation_sigma_deg * M_PI / 180.0;
  // Two frames' errors add up; 2.5 sigma covers nearly all of them.
  return 2.5 * f * (rot + o.bundle_adjustment.prior_position_sigma / o.min_depth);
}

std::vector<char> SelectAdjustedPoints(const Reconstruction& rec, int per_image) {
  std::vector<char> use(rec.points.size(), 0);
  std::vector<int> order;
  for (std::size_t p = 0; p < rec.points.size(); ++p) {
    if (!rec.points[p].triangulated) continue;
    use[p] = per_image == 0;
    order.push_back(static_cast<int>(p));
  }
  if (per_image == 0) return use;
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    return rec.points[a].inliers.size() > rec.points[b].inliers.size();
  });
  std::vector<int> count(rec.images.size(), 0);
  for (int p : order) {
    const std::vector<TrackElement>& obs = rec.points[p].inliers;
    bool needed = false;
    for (const TrackElement& e : obs) needed = needed || (!rec.images[e.image].excluded && count[e.image] < per_image);
    if (!needed) continue;
    use[p] = 1;
    for (const TrackElement& e : obs) ++count[e.image];
  }
  return use;
}

namespace {

void Exclude(RefineImage& image, std::string reason) {
  image.excluded = true;
  image.refined = false;
  image.unrefined_reason = std::move(reason);
  image.cam_from_world = image.prior_cam_from_world;
}

// Excludes images with too little support, absolute or against the median image (a frame whose
// prior is far off keeps only the stray matches that happen to fit it); returns how many now.
int ExcludeWeak(const PoseRefinementOptions& o, Reconstruction& rec) {
  std::vector<int> count(rec.images.size(), 0);
  for (const Point3D& p : rec.points) {
    if (!p.triangulated) continue;
    for (const TrackElement& e : p.inliers) ++count[e.image];
  }
  std::vector<int> active;
  for (std::size_t i = 0; i < rec.images.size(); ++i) {
    if (!rec.images[i].excluded) active.push_back(count[i]);
  }
  int needed = o.min_observations;
  if (!active.empty()) {
    std::nth_element(active.begin(), active.begin() + active.size() / 2, active.end());
    needed = std::max(needed, static_cast<int>(std::ceil(o.min_observation_fraction * active[active.size() / 2])));
  }
  int excluded = 0;
  for (std::size_t i = 0; i < rec.images.size(); ++i) {
    RefineImage& im = rec.images[i];
    if (im.excluded || count[i] >= needed) continue;
    Exclude(im, im.keypoints.empty()
                    ? std::string("no features")
                    : fmt::format("{} triangulated observations, {} needed ({} x the median frame's, at least {}); "
                                  "a prior far off or too little overlap",
                                  count[i], needed, o.min_observation_fraction, o.min_observations));
    ++excluded;
  }
  return excluded;
}

// Reverts images that moved from their prior by more than the tolerance.
int RevertFarMoves(const PoseRefinementOptions& o, Reconstruction& rec) {
  const double max_move = o.tolerance_sigmas * o.bundle_adjustment.prior_position_sigma;
  const double max_turn = o.tolerance_sigmas * o.bundle_adjustment.prior_rotation_sigma_deg;
  int reverted = 0;
  for (RefineImage& im : rec.images) {
    if (im.excluded) continue;
    const double move = (im.cam_from_world.Inverse().translation - im.prior_cam_from_world.Inverse().translation).norm();
    const double turn = RotationAngleDeg(im.cam_from_world.rotation, im.prior_cam_from_world.rotation);
    if (move <= max_move && turn <= max_turn) continue;
    Exclude(im, fmt::format("refinement moved it {:.3f} m / {:.2f} deg from its prior, beyond the tolerance "
                            "{:.3f} m / {:.2f} deg",
                            move, turn, max_move, max_turn));
    ++reverted;
  }
  return reverted;
}

}  // namespace

PoseRefinementResult RefinePoses(const PoseRefinementOptions& o, Reconstruction& rec) {
  o.Check();
  PoseRefinementResult result;
  for (RefineImage& im : rec.images) {
    im.cam_from_world = im.prior_cam_from_world;
    im.excluded = false;
    im.refined = false;
    im.unrefined_reason.clear();
    if (im.keypoints.empty()) Exclude(im, "no features");
  }
  UndistortKeypoints(rec);
  if (rec.points.empty()) {
    for (RefineImage& im : rec.images) {
      if (!im.excluded) Exclude(im, "no feature tracks shared with other frames");
    }
    result.unrefined = static_cast<int>(rec.images.size());
    return result;
  }
  const double final_gate = o.triangulation.max_reprojection_error;
  double gate = std::max(final_gate, PriorPixelGate(o, rec.camera));
  TriangulationOptions tri = o.triangulation;
  // Gates shrink to the final one; two more rounds at the final gate settle the inlier set.
  int final_rounds = 0;
  bool subset = false;  // some adjustment used only part of the points
  std::vector<std::size_t> last_inliers;
  for (int round = 0; final_rounds < 2 && round < 20; ++round) {
    tri.max_reprojection_error = gate;
    result.triangulation = TriangulatePoints(tri, rec);
    if (round == 0) {
      const double robust_gate = std::max(final_gate, o.median_gate_factor * ComputeReprojectionStats(rec).median);
      if (robust_gate < gate) {
        spdlog::info("refine round 0: gate {:.1f} px from the priors, {:.1f} px from the median residual", gate,
                     robust_gate);
        gate = robust_gate;
        tri.max_reprojection_error = gate;
        result.triangulation = TriangulatePoints(tri, rec);
      }
    }
    if (round == 0) result.reprojection_prior = ComputeReprojectionStats(rec);
    ExcludeWeak(o, rec);
    std::vector<std::size_t> inliers;
    for (const Point3D& p : rec.points) inliers.push_back(p.triangulated ? p.inliers.size() : 0);
    spdlog::info("refine round {}: gate {:.1f} px, {} of {} points triangulated", round, gate,
                 result.triangulation.triangulated, result.triangulation.attempted);
    if (inliers == last_inliers) {
      // Same observations as the adjustment just made: it would not move.
      gate = std::max(final_gate, gate * o.gate_shrink);
      if (gate == final_gate) ++final_rounds;
      continue;
    }
    last_inliers = std::move(inliers);
    const std::vector<char> use = SelectAdjustedPoints(rec, o.max_observations_per_image);
    subset = subset || std::find(use.begin(), use.end(), 0) != use.end();
    result.rounds.push_back(BundleAdjust(o.bundle_adjustment, rec, &use));
    const BundleAdjustmentSummary& ba = result.rounds.back();
    spdlog::info("refine round {}: bundle adjustment of {} images, {} points, {} observations ({}): {} iterations, "
                 "cost {:.6g} -> {:.6g}, {:.1f} s{}",
                 round, ba.images, ba.points, ba.residuals, ba.solver, ba.iterations, ba.initial_cost, ba.final_cost,
                 ba.seconds, ba.termination == "no_convergence" ? " (iteration cap reached)" : "");
    if (!result.rounds.back().usable) {
      spdlog::warn("bundle adjustment gave no usable solution: {}", result.rounds.back().report);
      break;
    }
    const int reverted = RevertFarMoves(o, rec);
    if (reverted > 0) spdlog::warn("{} frames moved beyond the prior tolerance and stay at their prior", reverted);
    gate = std::max(final_gate, gate * o.gate_shrink);
    if (gate == final_gate && reverted == 0) ++final_rounds;
  }
  if (subset && !result.rounds.empty() && result.rounds.back().usable) {
    // The points the adjustment left out, with the final poses.
    tri.max_reprojection_error = final_gate;
    result.triangulation = TriangulatePoints(tri, rec);
  }
  FilterObservations(rec, final_gate);
  ExcludeWeak(o, rec);
  for (RefineImage& im : rec.images) {
    if (!result.rounds.empty() && !result.rounds.back().usable && !im.excluded) {
      Exclude(im, "bundle adjustment failed: " + result.rounds.back().report);
    }
    im.refined = !im.excluded;
    im.refined ? ++result.refined : ++result.unrefined;
  }
  result.reprojection = ComputeReprojectionStats(rec);
  return result;
}

}  // namespace mavis
