// Exploration before a scan (paper, Alg. 2): a per-instance task map updated by ray casting
// LiDAR frames, the exploration rate α, exploration goals, and Check&Replan of the scan path.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "datasets/site.h"
#include "flight/planning/astar.h"
#include "flight/planning/scan_path.h"
#include "flight/planning/voxel_map.h"

namespace mavis {

struct ExplorationOptions {
  double tau = 0.7;            // τ: explored share of the neighbourhood before scanning
  double margin = 0.6;         // metres beyond D that belong to the instance's neighbourhood
  int column_goals = 4;        // goals evenly spaced around a column
  int wall_goals = 3;          // goals along a wall on its free side
  double max_range = 12.0;     // LiDAR returns beyond this clear the ray without a hit
  // Successive attempts fly the goals at these fractions of the safe band [h_min, h_max].
  std::vector<double> height_fractions = {0.5, 0.2, 0.8};
  void Check() const;
};

// The instance's neighbourhood: columns, the box of radius r + D + margin around the axis;
// walls, the slab from the front face to D + margin on the free side; z within [h_min, h_max].
Eigen::AlignedBox3d ExplorationRegion(const SiteInstance& instance, double distance, double h_min, double h_max,
                                      const ExplorationOptions& options);

// α = known voxels / all voxels of the region.
double ExplorationRate(const VoxelMap& task_map, const Eigen::AlignedBox3d& region);

// Goals of attempt k (0, 1, ...): columns, points around the centre at r + D; walls, points
// along the wall at D + margin on the free side; heights from height_fractions[k mod size].
std::vector<Eigen::Vector3d> ExplorationGoals(const SiteInstance& instance, double distance, double h_min,
                                              double h_max, int attempt, const ExplorationOptions& options);

// UpdateTaskMap: one LiDAR frame (sensor origin and returns, world frame) ray cast into the map.
void UpdateTaskMap(VoxelMap* task_map, const Eigen::Vector3d& origin, const std::vector<Eigen::Vector3d>& returns,
                   const ExplorationOptions& options);

// How far Check&Replan may move a blocked scan waypoint, in its own view frame (yaw kept):
// sideways and up/down by up to max_shift of the path's footprint, along the view axis from
// max_farther·D back to max_closer·D forward. Vertical moves stay within the path's z range.
struct ReplanOptions {
  double max_shift = 0.35;   // share of FOV_w / FOV_h (neighbours overlap by 0.3 of it)
  double max_farther = 0.2;  // share of D (the fly stage counts depths up to 1.25·D at target GSD)
  double max_closer = 0.4;   // share of D (closer only makes the GSD finer)
  double step = 0.1;         // candidate spacing, metres
  void Check() const;
};

// Check&Replan: a waypoint in a blocked voxel moves to the nearest free candidate (offsets
// normalised by footprint and D) from which the view axis is clear of occupied voxels for
// half the distance; when none is free it is dropped. Blocked legs between consecutive
// waypoints are replaced by A* detours (line-of-sight shortcut, yaw held from the leg's start).
// `moved`/`dropped` (optional) count the waypoints. Returns false when some leg has no detour.
bool CheckAndReplan(const VoxelMap& map, ScanPath* path, AStar* astar, const ReplanOptions& options = {},
                    int* moved = nullptr, int* dropped = nullptr);

// Visibility check of a wall's scan path against the prior map: face samples (the wall's points on
// its front face, one per `cell`) that no view of the path sees (the level camera at the waypoints, at
// each waypoint's yaw, and every `leg_step` along the legs; in the image, camera depth ≤ seen_depth·D,
// the ray clear) and that some free position in front of the wall sees (inside `fov_share` of the half
// fields of view, depth ≤ max_depth·D) get extra views there: candidates on a lattice of `step` within
// [h_min, h_max], at distances min_depth·D … max_depth·D from the face and at the yaws −normal +
// `yaw_offsets_deg`, with one voxel of clearance, chosen greedily by how many hidden samples they see (at
// least `min_gain`, at most `max_views` per wall); each goes where it lengthens the path least.
// Clutter close to a wall (pipes, stacks) hides cells from the nominal view; a lower, higher, sideways or
// turned view sees them between or past the clutter. Rays are tested against the prior-map points in a
// slab in front of the wall, each filling `occluder_radius` of a grid of `occluder_cell` aligned with the
// face: the 0.1 m world model closes gaps of a few centimetres (pipes 0.1 m apart) that this keeps open.
struct HiddenViewOptions {
  double cell = 0.1;        // face sample spacing, metres
  double step = 0.1;        // candidate lattice spacing, metres
  double leg_step = 0.3;    // views along the legs between waypoints, metres
  double min_depth = 0.5;   // share of D
  double max_depth = 1.2;   // share of D (the fly stage counts camera depths ≤ 1.25·D at target GSD)
  double seen_depth = 1.25; // share of D up to which the path's own views (whole image) count as seeing
  double fov_share = 0.9;   // share of the half fields of view that counts as seen
  int min_gain = 3;         // hidden samples a new view must see
  int max_views = 80;       // new views per wall
  // Yaws of the candidate views about −normal, degrees: turned views look behind clutter sideways.
  std::vector<double> yaw_offsets_deg = {0.0, 35.0, -35.0, 55.0, -55.0};
  double occluder_cell = 0.02;    // metres
  double occluder_radius = 0.035; // metres; about 0.7 of the prior map's point spacing (0.05 m survey voxels)
  double direction_bin_deg = 2.0; // hidden samples' free directions are tabulated on this grid
  void Check() const;
};

// Adds the views (see HiddenViewOptions) to `path`; returns how many. `clutter`: the prior map's points
// (all instances; those in front of the wall occlude). `hidden`/`recovered` (optional): samples no view
// saw before, and how many of them the new views see.
int AddHiddenViews(const VoxelMap& map, const SiteInstance& wall, const std::vector<Eigen::Vector3d>& points,
                   const std::vector<Eigen::Vector3d>& clutter, const CameraFov& fov, double h_min, double h_max,
                   ScanPath* path, const HiddenViewOptions& options = {}, int* hidden = nullptr,
                   int* recovered = nullptr);

}  // namespace mavis
