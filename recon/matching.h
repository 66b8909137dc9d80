// Matching guided by the prior poses: candidate pairs from frustum overlap and baseline, ratio
// test, an epipolar gate the prior error allows, RANSAC on the essential matrix, then tracks.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "recon/reconstruction.h"

namespace mavis {

struct MatchingOptions {
  double min_baseline = 0.02;        // m; closer pairs add no parallax
  double max_baseline = 4.0;         // m
  double max_view_angle_deg = 70.0;  // between optical axes
  // m, typical distance to the structure; frusta are sampled around it. 0: estimated from the
  // data (EstimateSceneDepth), falling back to kDefaultSceneDepth.
  double scene_depth = 0.0;
  double min_overlap = 0.25;         // fraction of one frustum's samples the other sees (both ways)
  // Partners each image chooses (SelectPairs): pair_budget / images, within
  // [min_pairs_per_image, max_pairs_per_image]. Small captures get many partners (each is a
  // distinct viewpoint, and matching them is cheap in all); from pair_budget / min_pairs_per_image
  // images on, every image gets the minimum and the pairs grow linearly with the frames.
  int max_pairs_per_image = 24;
  int min_pairs_per_image = 4;
  int pair_budget = 1500;
  // deg; a partner's score is its overlap times min(1, parallax / target_parallax) times
  // (1 - axis angle / max_view_angle), the parallax being the angle the baseline subtends at
  // scene_depth: a neighbour a few cm away in a dense capture adds little over one further along.
  double target_parallax_deg = 8.0;
  // A candidate closer to an already chosen partner than this share of its own baseline is
  // postponed: first pass at this share (1: partners in different directions), second at half
  // of it (different baselines), then by score alone.
  double partner_spread = 1.0;
  double ratio = 0.8;                // Lowe's ratio test
  double epipolar_sigmas = 3.0;      // Sampson gate in units of what the prior errors explain
  double ransac_threshold_px = 2.0;  // essential-matrix RANSAC on undistorted keypoints
  int min_matches = 15;              // a pair with fewer verified matches is dropped
  void Check() const;
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(MatchingOptions, min_baseline, max_baseline, max_view_angle_deg,
                                                scene_depth, min_overlap, max_pairs_per_image, min_pairs_per_image,
                                                pair_budget, target_parallax_deg,
                                                partner_spread, ratio, epipolar_sigmas, ransac_threshold_px,
                                                min_matches)

inline constexpr double kDefaultSceneDepth = 2.5;  // m: what the defaults of metre-valued options assume

struct SceneDepth {
  double depth = kDefaultSceneDepth;
  std::string source = "default";  // "sparse points", "optical axes" or "default"
  int frames = 0;                  // frames that gave an estimate
};
// The typical distance from the cameras to what they look at, from the priors: the median over
// frames of the median depth of the sparse `points` in view (an imported model's); without
// points, of where the frame's optical axis passes closest to those of frames looking at the
// same thing (axes 5°..max_view_angle_deg apart, meeting ahead of both within a quarter of the
// distance). Neither (e.g. parallel axes along a wall) with fewer than 3 frames: the default.
SceneDepth EstimateSceneDepth(const Reconstruction& reconstruction, const std::vector<Eigen::Vector3d>& points,
                              double max_view_angle_deg);

// Partners per image SelectPairs lets each of `images` images choose.
int PartnersPerImage(const MatchingOptions& options, int images);

// Pairs (i < j) of images worth matching, judged from cam_from_world (scene_depth > 0): every
// image chooses at most PartnersPerImage partners (so at most that many pairs per image in
// all), greedily by score among candidates spread apart (partner_spread), then by score alone.
// Scoring is over all pairs (n² / 2 overlap tests, ~0.5 s for 1000 frames on 2 cores).
std::vector<std::pair<int, int>> SelectPairs(const MatchingOptions& options, const Reconstruction& reconstruction);

// Sampson distance (normalised image plane) of x2ᵀ E x1 for normalised rays x1, x2.
double SampsonDistance(const Eigen::Matrix3d& essential, const Eigen::Vector2d& x1, const Eigen::Vector2d& x2);
// E of cam2_from_cam1 = cam2_from_world * cam1_from_world⁻¹.
Eigen::Matrix3d EssentialFromPoses(const Rigid3d& cam1_from_world, const Rigid3d& cam2_from_world);

struct PairMatches {
  int image1 = -1, image2 = -1;
  std::vector<std::pair<int, int>> matches;  // keypoint indices
  // RANSAC's relative pose contradicted the priors (e.g. a symmetric structure matched face to
  // face): the pair was dropped. Deviations of that pose from the prior's, for the log.
  bool prior_conflict = false;
  double rotation_deviation_deg = 0.0;
  double direction_deviation_deg = 0.0;
};

// What the priors allow a pair to deviate by: the Sampson gate on the normalised plane and
// the relative rotation (deg) RANSAC may find, from the prior sigmas (RMS over three axes)
// of two frames. The position sigma also bounds the baseline direction (per pair).
struct PairTolerance {
  double sampson = 0.0;
  double rotation_deg = 0.0;
  double position_m = 0.0;
};
PairTolerance PairToleranceFromPriors(const MatchingOptions& options, const Camera& camera,
                                      double prior_position_sigma, double prior_rotation_sigma_deg);

// Matches one pair (rays must be filled: UndistortKeypoints). A pair whose essential matrix
// gives a relative pose outside the tolerance is dropped (prior_conflict, no matches).
PairMatches MatchPair(const MatchingOptions& options, const Reconstruction& reconstruction, int image1, int image2,
                      const cv::Mat& descriptors1, const cv::Mat& descriptors2, const PairTolerance& tolerance);

// Union-find over matched keypoints; a track with two keypoints in one image is dropped.
// Replaces reconstruction.points with untriangulated tracks. Returns the tracks dropped.
int BuildTracks(const std::vector<PairMatches>& pairs, Reconstruction& reconstruction);

}  // namespace mavis
