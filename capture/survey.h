// The mapping flight: a lawn-mower at mid-height with the LiDAR, frames registered with a
// slightly drifting pose estimate and fused into the voxel-downsampled prior map map.ply.
#pragma once

#include <cstdint>
#include <filesystem>

#include <nlohmann/json.hpp>

#include "capture/lidar.h"
#include "capture/paths.h"
#include "capture/trajectory.h"
#include "datasets/point_cloud.h"
#include "datasets/site.h"

namespace mavis {

struct SurveyOptions {
  SurveyPathOptions path;
  double speed = 1.5;                // cruise speed, m/s
  double lidar_roll_deg = 90.0;      // LiDAR rolled on its side: its 360° sweep sees floor, roof and walls
  double voxel = 0.05;               // map voxel size, m
  // Odometry drift of the pose estimate (random walks per √s): position per axis (z half),
  // yaw; plus white jitter per LiDAR frame. After a 10-minute flight: ~10 cm and ~0.2°.
  double drift_position = 0.004;     // m/√s
  double drift_yaw_deg = 0.008;      // °/√s
  double jitter_position = 0.005;    // m per frame
  std::uint64_t seed = 0;
  double points_per_second = 200000.0;  // LiDAR rate (the Mid-360 figure)
  double range_noise = 0.02;            // m

  void Check() const;
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(SurveyOptions, path, speed, lidar_roll_deg, voxel, drift_position,
                                                drift_yaw_deg, jitter_position, seed, points_per_second, range_noise)

struct SurveyResult {
  LabelledCloud map;                 // voxel centroids, majority label, its instance
  Trajectory truth;                  // world_from_body
  Trajectory estimate;               // world_from_body as the drifting odometry saw it
  std::size_t points_simulated = 0;
  double seconds_flown = 0.0;
  double path_length = 0.0;
  double final_drift = 0.0;          // m, estimate vs truth at the end
};

SurveyResult RunSurvey(const Site& site, const SurveyOptions& options);

// Writes DIR/map.ply (x y z label instance), trajectory_gt.tum and trajectory.tum (world_from_body)
// and survey.json (options and figures); each file atomically.
void WriteSurvey(const std::filesystem::path& dir, const SurveyResult& result, const SurveyOptions& options);

}  // namespace mavis
