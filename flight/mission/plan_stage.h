// The `plan` stage: scan paths for every column and wall instance, their visiting order and
// the transit legs between them, written as paths/<id>.tum and plan.json.
#pragma once

#include <filesystem>
#include <map>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "core/camera.h"
#include "datasets/site.h"
#include "flight/planning/scan_path.h"
#include "flight/planning/trajectory_optimizer.h"

namespace mavis {

struct PlanOptions {
  ScanPathOptions scan;
  double resolution = 0.1;      // world model voxel size r (metres)
  double inflation = 0.3;       // world model inflation (metres)
  double transit_speed = 2.0;   // m/s between instances
  double scan_speed = 0.5;      // m/s along scan paths (sets the TUM timestamps)
  bool has_start = false;       // false: start at the first instance's entry
  Eigen::Vector3d start = Eigen::Vector3d::Zero();
  void Check() const;
};

struct InstancePlan {
  SiteInstance instance;
  ScanPath path;
  std::vector<Eigen::Vector3d> transit;  // from the previous exit (or start) to this path's entry
  double transit_length = 0.0;
  bool transit_found = true;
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

// `instance_points`: prior-map points per instance id (walls use them for the projection);
// `world`: the world model for transit legs and Check&Replan (may be empty).
MissionPlan PlanMission(const std::vector<SiteInstance>& instances, const Camera& camera,
                        const std::map<int, std::vector<Eigen::Vector3d>>& instance_points, const VoxelMap& world,
                        double z_min, double z_max, const PlanOptions& options);

// paths/<id>.tum (world_from_cam, timestamps at scan_speed along the path) and plan.json;
// written in a staging folder and renamed onto `out_dir`.
nlohmann::json PlanToJson(const MissionPlan& plan, const Camera& camera, const PlanOptions& options);
void WritePlan(const MissionPlan& plan, const Camera& camera, const PlanOptions& options,
               const std::filesystem::path& out_dir);

}  // namespace mavis
