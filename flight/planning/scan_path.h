// Instance-aware scan paths: spirals around columns, complete-coverage sweeps of walls,
// and the order in which a mission visits the instances (paper, Sec. III-B-2).
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/camera.h"
#include "datasets/site.h"
#include "flight/planning/fov.h"

namespace mavis {

struct ScanPathOptions {
  double gsd_mm_per_px = 1.5;     // target ground sample distance; sets D = GSD·fx/1000
  double shooting_distance = 0;   // > 0 overrides the GSD rule (metres)
  double min_distance = 0.8;      // D is clamped to [min_distance, max_distance]
  double max_distance = 4.0;
  double overlap_turns = 0.3;     // share of FOV_h shared by consecutive spiral turns / wall rows
  double overlap_strips = 0.3;    // share of FOV_w shared by neighbouring views / wall columns
  double ground_margin = 0.8;     // h_min = ground top + ground_margin
  double roof_margin = 0.6;       // h_max = roof bottom − roof_margin
  int min_waypoints_per_turn = 8;
  // Columns: a level turn at h_min and one at h_max (two turns more). The paper's pure spiral sees
  // the far side of its first turn only from above h_min, the near side of its last from below h_max.
  bool level_ends = true;
  // Walls: the cells of the first and last rows and columns fly up to D·(1 + edge_stretch) from the
  // face so their footprint reaches the wall's bottom, top and ends by edge_margin (a row clamped to
  // the safe band at D would leave the bottom and top strips unseen: 0.08 m each on a 4 m wall).
  double edge_stretch = 0.2;
  double edge_margin = 0.05;  // metres
  void Check() const;
};

// A camera pose on a scan path: position and yaw (the camera looks horizontally along yaw).
struct ScanWaypoint {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  double yaw = 0.0;
};

// world_from_cam of a horizontal camera (OpenCV axes: z along yaw, y down).
Eigen::Quaterniond CameraRotationFromYaw(double yaw);

struct ScanPath {
  int instance = -1;
  double distance = 0.0;  // D
  Footprint footprint;    // at D
  int turns = 0;          // columns: n; walls: rows of the coverage grid
  int per_turn = 0;       // columns: m; walls: columns of the coverage grid
  std::vector<ScanWaypoint> waypoints;
  double Length() const;
};

double ShootingDistance(const Camera& camera, const ScanPathOptions& options);

// Spiral x = r_s cos θ_i, y = r_s sin θ_i, z = (h_max − h_min)/(2πn)·θ_i + h_min around the
// column axis with r_s = r + D, n = ⌈(h_max − h_min)/FOV_h⌉ (with overlap), θ_i = 2πi/m +
// start_angle, i = 0..m·n, m from the circumference over FOV_w; the camera faces the axis.
// With options.level_ends, i = 0..m·(n + 2) and z = clamp(h_min + (h_max − h_min)/n·(θ/2π − 1)).
// `turns` stays n (the climbing turns).
ScanPath ColumnSpiral(const SiteInstance& column, const Camera& camera, double h_min, double h_max,
                      const ScanPathOptions& options, double start_angle = 0.0);

// Complete-coverage grid of the paper's Algorithm 1. Cells hold −1000 (obstacle) or 50/j
// (free, j = 1-based column); from `start` the planner moves to the 8-neighbour of highest
// value, covered cells drop to 0, and when every neighbour is covered it walks the shortest
// free-cell path to the nearest uncovered cell. Returns the visited cells (row, col) in order.
std::vector<Eigen::Vector2i> CoverageGridPath(const std::vector<std::vector<bool>>& free_cells,
                                              Eigen::Vector2i start);

// The offset of a wall's front face along its horizontal unit normal `n` (pointing to the free side):
// the 98 % quantile of the points' offsets. Not the largest: a LiDAR map's wall is centimetres thick
// from noise and drift, with outliers tens of centimetres in front.
double WallFront(const std::vector<Eigen::Vector3d>& points, const Eigen::Vector3d& n);

// Walls: the wall points are projected onto the plane at distance D along `wall.normal`
// (pointing to the free side), cv::minAreaRect bounds the projection, cells of one footprint
// (with overlap) tile the rectangle, cells outside [h_min, h_max] move to the band's edge (obstacles
// where a row already flies), edge cells move back (edge_stretch) until they see the rectangle's
// border, and the coverage path over the cells becomes the waypoints (camera facing −normal).
// `points` may be empty: the instance's rectangle (centre, size, yaw) is used instead.
ScanPath WallCoverage(const SiteInstance& wall, const std::vector<Eigen::Vector3d>& points,
                      const Camera& camera, double h_min, double h_max, const ScanPathOptions& options);

// Visiting order of the instances from `start`: nearest neighbour then 2-opt on the open
// tour over `entries` (the first waypoint of each path). Returns indices into `entries`.
std::vector<int> TourOrder(const Eigen::Vector3d& start, const std::vector<Eigen::Vector3d>& entries);

}  // namespace mavis
