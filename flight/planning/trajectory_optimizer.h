// Collision-free, feasible trajectories: an initial uniform B-spline through the waypoints,
// then EGO-Planner-style optimisation (A* guide paths, {p, v} anchor pairs, L-BFGS, rebound
// checks, time re-allocation) of the paper's cost λc·J_c + λs·J_s + λd·J_d.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "flight/planning/astar.h"
#include "flight/planning/bspline.h"
#include "flight/planning/lbfgs.h"
#include "flight/planning/voxel_map.h"

namespace mavis {

struct TrajectoryOptions {
  double max_velocity = 2.0;       // m/s (between instances; 0.5 while scanning)
  double max_acceleration = 3.0;   // m/s²
  double max_jerk = 15.0;          // m/s³
  double control_spacing = 0.3;    // metres between control points at max_velocity
  double lambda_collision = 20.0;  // λc
  double lambda_smooth = 1.0;      // λs
  double lambda_feasibility = 5.0; // λd
  Eigen::Vector3d feasibility_weights = Eigen::Vector3d(1.0, 1.0, 0.1);  // w_v, w_a, w_j
  double safe_distance = 0.2;      // S_f, metres beyond the inflated obstacles
  int max_rebounds = 10;
  double feasibility_tolerance = 1.02;  // re-allocate time above this ratio of a limit
  LbfgsOptions lbfgs = Solver();
  AStarOptions astar = GuideSearch();  // guide paths need not be optimal: weighted A*
  void Check() const;
  static LbfgsOptions Solver() {
    LbfgsOptions o;
    o.max_iterations = 200;
    o.gradient_tolerance = 1e-5;
    o.cost_tolerance = 1e-8;
    return o;
  }
  static AStarOptions GuideSearch() {
    AStarOptions o;
    o.heuristic_weight = 3.0;
    o.coarsening = 2;  // 0.2 m cells at 0.1 m voxels; a failed coarse search retries on the voxels
    return o;
  }
};

struct TrajectoryStart {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  Eigen::Vector3d acceleration = Eigen::Vector3d::Zero();
};

struct TrajectoryStats {
  bool success = false;
  double t_generate_ms = 0.0;  // T_G: initial B-spline
  double t_optimize_ms = 0.0;  // T_opt: L-BFGS over all rebounds (without A*)
  double t_astar_ms = 0.0;     // T_A*: guide paths
  int astar_expansions = 0;     // cells expanded by all A* searches of the plan
  int rebounds = 0;
  int reallocations = 0;
  int iterations = 0;
  int control_points = 0;
  double length = 0.0;         // L_final
  double duration = 0.0;
  Eigen::Vector3d max_derivatives = Eigen::Vector3d::Zero();  // of the final control points
};

class TrajectoryOptimizer {
 public:
  explicit TrajectoryOptimizer(TrajectoryOptions options = {});
  const TrajectoryOptions& options() const { return options_; }

  // From `start` through `waypoints` (the last one is the goal, reached at rest).
  bool Plan(const VoxelMap& map, const TrajectoryStart& start, const std::vector<Eigen::Vector3d>& waypoints,
            UniformBspline* trajectory, TrajectoryStats* stats);

  // Plan&MoveToGoal over any distance: when the straight line is blocked, an A* path on the
  // inflated grid (line-of-sight shortcut) gives the waypoints, then Plan(). The route is searched
  // around start and goal first, then across the map's whole extent (on a coarser lattice when
  // that box exceeds the A* cell cap).
  bool PlanToGoal(const VoxelMap& map, const TrajectoryStart& start, const Eigen::Vector3d& goal,
                  UniformBspline* trajectory, TrajectoryStats* stats);

  // The initial B-spline: the polyline timed by a trapezoidal speed profile, sampled every dt =
  // control_spacing / max_velocity (`control_spacing` 0: the option's).
  UniformBspline InitialTrajectory(const TrajectoryStart& start, const std::vector<Eigen::Vector3d>& waypoints,
                                   double control_spacing = 0.0) const;

  // Any sampled point of the curve in a blocked voxel.
  static bool InCollision(const VoxelMap& map, const UniformBspline& trajectory);

 private:
  // Adds anchor pairs for the colliding stretches of q; false when A* finds no guide path.
  bool AddAnchors(const VoxelMap& map, const std::vector<Eigen::Vector3d>& q, double dt,
                  std::vector<AnchorPair>* pairs, TrajectoryStats* stats, bool* any);
  void Optimize(std::vector<Eigen::Vector3d>* q, double dt, const std::vector<AnchorPair>& pairs, double lambda_c,
                TrajectoryStats* stats);
  // Plan() with control points `control_spacing` metres apart at max_velocity.
  bool PlanWithSpacing(const VoxelMap& map, const TrajectoryStart& start, const std::vector<Eigen::Vector3d>& waypoints,
                       double control_spacing, UniformBspline* trajectory, TrajectoryStats* stats);
  // The global route of PlanToGoal: in the box around start and goal, then across the map.
  AStarResult GlobalRoute(const VoxelMap& map, const Eigen::Vector3d& start, const Eigen::Vector3d& goal);

  TrajectoryOptions options_;
  AStar astar_;       // guide paths (options.astar)
  AStar fine_astar_;  // guide paths on the voxels when a coarse guide search fails
  AStar global_astar_;  // PlanToGoal's route in the box around start and goal
  AStar map_astar_;     // the same across the map's extent
};

}  // namespace mavis
