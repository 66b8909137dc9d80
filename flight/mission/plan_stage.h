// The `plan` stage: scan paths for every column and wall instance, their visiting order and
// the transit legs between them, written as paths/<id>.tum and plan.json.
#pragma once

#include <filesystem>
#include <map>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "core/camera.h"
#include "datasets/point_cloud.h"
#include "datasets/site.h"
#include "flight/planning/exploration.h"
#include "flight/planning/scan_path.h"
#include "flight/planning/trajectory_optimizer.h"

namespace mavis {

struct PlanOptions {
  ScanPathOptions scan;
  double resolution = 0.1;      // world model voxel size r (metres)
  double inflation = 0.3;       // world model inflation (metres)
  double transit_speed = 2.0;   // m/s between instances
  double scan_speed = 0.5;      // m/s along scan paths (sets the TUM timestamps)
  double yaw_rate = 1.0;        // rad/s: a turn takes time in the timestamps too (a turn on the spot)
  bool has_start = false;       // false: start at the first instance's entry
  Eigen::Vector3d start = Eigen::Vector3d::Zero();
  // Walls: views added where clutter hides cells from the sweep (max_views 0: none).
  HiddenViewOptions hidden_views;
  void Check() const;
};

NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(ScanPathOptions, gsd_mm_per_px, shooting_distance, min_distance,
                                                max_distance, overlap_turns, overlap_strips, ground_margin, roof_margin,
                                                min_waypoints_per_turn, level_ends, edge_stretch, edge_margin)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(HiddenViewOptions, cell, step, leg_step, min_depth, max_depth,
                                                seen_depth, fov_share, min_gain, max_views, yaw_offsets_deg,
                                                occluder_cell, occluder_radius, direction_bin_deg)
// A batch config's plan options (a start point is a command-line option only).
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(PlanOptions, scan, resolution, inflation, transit_speed, scan_speed,
                                                yaw_rate, hidden_views)

// The camera scan paths are planned for unless told otherwise (W, H, fx, fy, cx, cy); the
// flight renders it scaled by FlyOptions::camera_scale.
inline Camera DefaultPlanCamera() { return Camera::Pinhole(1280, 960, 900, 900, 640, 480); }

struct InstancePlan {
  SiteInstance instance;
  ScanPath path;
  std::vector<Eigen::Vector3d> transit;  // from the previous exit (or start) to this path's entry
  double transit_length = 0.0;
  bool transit_found = true;
  double h_min = 0.0, h_max = 0.0;           // the instance's safe band (LocalSafeBand)
  int replan_moved = 0, replan_dropped = 0;  // blocked waypoints Check&Replan moved / dropped
  // Walls: views AddHiddenViews added, face samples the sweep did not see, and those the new views see.
  int hidden_views = 0, hidden_samples = 0, hidden_recovered = 0;
};

struct MissionPlan {
  double h_min = 0.0, h_max = 0.0;
  CameraFov fov;
  std::vector<InstancePlan> instances;  // in visiting order
  double scan_length = 0.0, transit_length = 0.0;
};

// The safe band [h_min, h_max]: ground top + margin to roof bottom − margin, from the ground
// and roof instances when present, else from `z_min`/`z_max` (the map's or site's extent).
void SafeBand(const std::vector<SiteInstance>& instances, double z_min, double z_max, const ScanPathOptions& options,
              double* h_min, double* h_max);

// The safe band around `instance`: [h_min, h_max] (the global band, in and out) widened to the ground
// and roof instances' points within `reach` of its footprint (the 98 % quantile of the ground's heights
// plus the ground margin, the 2 % quantile of the roof's minus the roof margin, each over the points
// within 0.15 m of their median, so clutter merged into the roof or floor instance does not count).
// The global band comes from the instances' extents, so a raised floor in one corner (the `paper`
// site's 1.2 m loading dock) lifts it everywhere; locally it holds only where the dock is most of the
// floor points.
void LocalSafeBand(const SiteInstance& instance, double reach, const std::vector<SiteInstance>& instances,
                   const std::map<int, std::vector<Eigen::Vector3d>>& instance_points, const ScanPathOptions& options,
                   double* h_min, double* h_max);

// `instance_points`: prior-map points per instance id (walls use them for the projection);
// `world`: the world model for transit legs and Check&Replan (may be empty); `map_points`: the whole
// prior map, the clutter the hidden-view pass tests rays against.
MissionPlan PlanMission(const std::vector<SiteInstance>& instances, const Camera& camera,
                        const std::map<int, std::vector<Eigen::Vector3d>>& instance_points, const VoxelMap& world,
                        const std::vector<Eigen::Vector3d>& map_points, double z_min, double z_max,
                        const PlanOptions& options);

// The prior map for planning: `map_file` when given, else SITE/../survey/map.ply when present,
// else points sampled on the site mesh (400 /m², about the 0.05 m spacing of a survey map).
LabelledCloud LoadPriorMap(const std::filesystem::path& site_dir, const std::filesystem::path& map_file);

// The site instance a detected one stands for (the segment stage numbers its own): the nearest
// of the same class whose centre lies within `max_distance` horizontally, else null.
const SiteInstance* MatchSiteInstance(const std::vector<SiteInstance>& site_instances, const SiteInstance& detected,
                                      double max_distance = 1.0);

// The instances of an instances.json (segment's) or site.json; throws InputError naming the entry.
std::vector<SiteInstance> ReadInstancesFile(const std::filesystem::path& file);

// The world model of a building's prior map, as `plan` and `fly` build it: BuildWorldModel closed at
// its extent (VoxelMap::CloseAtExtent), so nothing is planned outside the mapped building.
VoxelMap PriorWorldModel(const std::vector<Eigen::Vector3d>& points, double resolution, double inflation);

// The whole `plan` stage from files: the instances of `instances_file`, wall points from the
// segments.ply beside it (else the map's instance ids), the prior map (LoadPriorMap), and
// WritePlan into `out_dir`. Returns a summary (instances, scan and transit lengths, D).
nlohmann::json PlanFromFiles(const PlanOptions& options, const Camera& camera, const std::filesystem::path& site_dir,
                             const std::filesystem::path& instances_file, const std::filesystem::path& map_file,
                             const std::filesystem::path& out_dir);

// paths/<id>.tum (world_from_cam, timestamps at scan_speed along the path) and plan.json;
// written in a staging folder and renamed onto `out_dir`.
nlohmann::json PlanToJson(const MissionPlan& plan, const Camera& camera, const PlanOptions& options);
void WritePlan(const MissionPlan& plan, const Camera& camera, const PlanOptions& options,
               const std::filesystem::path& out_dir);

}  // namespace mavis
