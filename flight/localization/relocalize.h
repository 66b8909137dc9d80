// Global relocalisation (the paper's §Global Relocalisation, issue 16): the pose of a "kidnapped"
// MAV from one LiDAR scan (or a short local map of a few) against the prior map, with no initial
// guess but gravity. The IMU gives roll and pitch, so the scan is levelled first and only x, y, z
// and yaw are searched: FPFH features of the thinned map (computed once) and scan, matched in
// feature space (k candidates each), an exhaustive consensus over yaw and position (every match
// votes; with gravity that is cheap and needs no random draws), least squares on each peak's
// inliers, then VGICP (flight/localization/vgicp.h) from the best distinct peaks. The answer
// is accepted only if enough scan points lie on the map at the refined pose and no distinct
// hypothesis fits nearly as well (a repetitive column grid). docs/localization.md, section
// Relocalisation.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/rigid3.h"
#include "flight/localization/vgicp.h"

namespace mavis {

struct RelocalizerOptions {
  double feature_voxel = 0.4;     // m: map and scan are thinned to one centroid per voxel for the features
  double normal_radius = 0.9;     // m: support of a point's normal (PCL NormalEstimation)
  double feature_radius = 1.6;    // m: support of its FPFH (must be > normal_radius)
  // A point whose FPFH has at least this share in the three zero-angle bins lies inside a plane
  // (floor, roof, a wall's middle): it looks like every other such point and is not matched.
  double max_planar_share = 0.8;
  int max_scan_features = 1500;   // scan keypoints matched at most (evenly strided)
  // Map candidates per scan keypoint: its k nearest in FPFH space. Many: in a hall a local descriptor
  // repeats along every wall foot and column, so the right map point is rarely among the first few.
  int feature_neighbors = 300;
  // FLANN's ε: neighbours within (1 + ε) of the true k-th distance are accepted. Approximate search
  // halved the matching time in `paper` at the same success rate.
  double feature_search_epsilon = 2.0;
  double max_normal_z_difference = 0.3;  // a match whose levelled normals differ more in z is dropped
  // Consensus (a Hough transform over x, y, z and yaw): at every yaw, in steps of yaw_step_deg, each
  // match with near-horizontal normals (|n_z| <= max_vote_normal_z) whose normals agree with that yaw
  // within normal_yaw_tolerance_deg votes for the sensor position m − R s in a grid of vote_cell
  // (each vote counts in the 2 x 2 x 2 cells around it, each scan keypoint once per cell).
  double yaw_step_deg = 1.0;
  double normal_yaw_tolerance_deg = 20.0;
  double max_vote_normal_z = 0.5;
  double vote_cell = 0.5;         // m
  double inlier_distance = 0.6;   // m: a match agrees with a hypothesis within this (least-squares refinement)
  int candidates = 16;            // distinct best peaks, refined by least squares and scored at coarse_fitness_distance
  double coarse_fitness_distance = 0.3;  // m
  int hypotheses = 3;             // the best of those go on to VGICP
  double distinct_distance = 1.0; // m: hypotheses closer than this and distinct_deg are the same one
  double distinct_deg = 10.0;
  VgicpOptions vgicp;             // the refinement; its voxel_size is the map's too
  double scan_voxel = 0.2;        // m: the scan is thinned to one point per voxel for VGICP and the fitness
  double fitness_distance = 0.1;  // m: a scan point fits if it lies this close to a map voxel's plane
  double min_fitness = 0.9;       // share of scan points that fit: below it the answer is rejected
  double min_fitness_margin = 0.05;  // the best distinct alternative must fit at least this much less
  // Threads: the process budget (core/parallel.h SetNumThreads). Nothing is random and the result
  // does not depend on the threads.
  void Check() const;  // throws InputError naming the field
};

struct RelocalizationResult {
  Rigid3d map_from_scan;          // the refined pose (meaningful when accepted, else the best rejected one)
  bool accepted = false;
  std::string reason;             // "accepted", or why not
  double fitness = 0.0;           // share of the thinned scan within fitness_distance of the map at the pose
  double second_fitness = 0.0;    // the best distinct alternative's (0 when there was none)
  int keypoints = 0;              // scan keypoints matched
  int matches = 0;                // feature matches (keypoint, map candidate) after the normal check
  int votes = 0;                   // the chosen hypothesis' peak in the consensus grid
  int inliers = 0;                // keypoints agreeing with it after its least-squares refinement
  double seconds = 0.0;           // wall time of Relocalize
};

// The prior map indexed once (thinned cloud, normals, FPFH keypoints and their search tree, the
// VGICP voxel map); then Relocalize is const and may be called from several threads.
class Relocalizer {
 public:
  // `map_points` in the world frame, z up (a levelled prior map: map.ply of `mavis survey`).
  explicit Relocalizer(const std::vector<Eigen::Vector3f>& map_points, const RelocalizerOptions& options = {});
  ~Relocalizer();
  Relocalizer(const Relocalizer&) = delete;
  Relocalizer& operator=(const Relocalizer&) = delete;

  const RelocalizerOptions& options() const;
  std::size_t num_map_keypoints() const;

  // `scan_points` in the sensor frame, the sensor at its origin (normals face it); a short local
  // map of several scans works the same if expressed in one of their frames. `gravity_in_scan`:
  // the direction of gravity in that frame (any length), e.g. R̂ᵀ·(0, 0, −1) from the estimator's
  // attitude or the accelerometer at rest. Throws InputError on a scan without finite points or a
  // zero or non-finite gravity; a scan that matches nothing is a rejected result, not an error.
  RelocalizationResult Relocalize(const std::vector<Eigen::Vector3f>& scan_points,
                                  const Eigen::Vector3d& gravity_in_scan) const;

 private:
  struct Index;  // PCL types live in relocalize.cc only
  std::unique_ptr<Index> index_;
};

}  // namespace mavis
