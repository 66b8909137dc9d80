// The `fly` stage: the closed-loop mission over a plan. Per instance, Check&Replan of the scan
// path, the transit to it, exploration with the simulated LiDAR until α ≥ τ, then the scan, all planned by the
// trajectory optimiser and flown by the tracker on the quadrotor model (on the true state, or on
// the ESKF's estimate from the simulated IMU and LiDAR: `estimator`); the flight becomes a capture
// log (frames only during scans) with the reference, tracking, estimate, collision and coverage figures.
// The mission's states are mission/mission.h's `Mission`.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "capture/imu.h"
#include "capture/scripted_capture.h"
#include "flight/control/quadrotor.h"
#include "flight/control/tracker.h"
#include "flight/localization/localize.h"
#include "flight/planning/exploration.h"
#include "flight/planning/trajectory_optimizer.h"

namespace mavis {

struct FlyOptions {
  // Camera, frame rate, exposure, pose noise, IMU/LiDAR output of the log. width/height 0: the
  // plan's camera scaled by `camera_scale` (same field of view; hfov_deg is then ignored).
  CaptureOptions capture = DefaultCapture();
  double camera_scale = 0.5;
  std::vector<int> instances;        // fly only these instance ids (empty: every instance of the plan)
  std::vector<std::string> classes;  // fly only these classes ("column", "wall"; empty: both)
  int max_instances = 0;             // > 0: at most this many, in the plan's order
  std::string map;                   // prior map PLY (empty: SITE/../survey/map.ply, else mesh samples)
  double transit_speed = 2.0;        // m/s between instances and during exploration
  double scan_speed = 0.5;           // m/s along scan paths
  double max_yaw_rate = 1.0;         // rad/s of the reference yaw
  double inflation = 0.3;            // world model inflation, metres
  bool explore = true;               // fly exploration goals until α ≥ τ before each scan
  int max_exploration_attempts = 3;
  int lidar_ray_stride = 8;          // every n-th LiDAR return updates the task map
  // During scans one LiDAR frame every this many seconds updates the task map (transits and
  // exploration use every frame; 0: every frame).
  double scan_lidar_period = 1.0;
  ExplorationOptions exploration;
  TrajectoryOptions trajectory;      // max_velocity is replaced by transit_speed / scan_speed
  QuadrotorParams quadrotor;        // its seed is replaced by capture.seed + 1 (one seed a flight)
  TrackerOptions tracker;
  double record_rate = 100.0;        // Hz of the flown and reference body poses
  double body_radius = 0.2;          // contact when the true geometry is closer to the body centre
  // Coverage: surface samples per m² of each column's sides and wall's front face; a sample is
  // seen by a kept frame (blur ≤ max_blur_px) when in view, unoccluded, facing the camera and at
  // a depth ≤ D·(1 + gsd_tolerance), i.e. at the plan camera's target GSD (within the tolerance).
  double coverage_density = 200.0;
  double gsd_tolerance = 0.25;
  double max_blur_px = 3.0;          // triage's default blur threshold
  // What the vehicle flies on. "truth": the tracker and planners see the simulator's state.
  // "eskf": the OnlineEstimator (IMU at imu.rate, a LiDAR scan every 1/10 s, registered against
  // the prior map) is all they see; the simulator keeps the truth for the LiDAR, collisions and
  // scores, poses.tum is the estimate and covariance.csv its covariance per frame.
  std::string estimator = "truth";
  LocalizationOptions localization;  // the estimator's options and fault bounds (its log-only fields unused)
  ImuOptions imu;                    // the simulated IMU; its seed is replaced by capture.seed + 2, gravity by the quadrotor's
  // On an estimator fault: hover on the estimate for fault_hold_seconds, then "hold" ends the
  // mission there, "land" descends at land_speed to the first blocked voxel (floor + inflation) below.
  std::string fault_action = "hold";
  double fault_hold_seconds = 2.0;
  double land_speed = 0.3;           // m/s
  // Fault injection (tests, benchmarks): the LiDAR returns nothing for these seconds from this
  // flight time (< 0: never).
  double lidar_dropout_start = -1.0;
  double lidar_dropout_seconds = 0.0;
  void Check() const;
  static CaptureOptions DefaultCapture() {
    CaptureOptions c;
    c.width = 0;
    c.height = 0;
    c.fps = 2.0;
    c.subframes = 4;
    c.lidar = false;  // 20 k points every 0.1 s make gigabytes over a mission; --lidar writes them
    return c;
  }
};

// The options a batch config sets (the vehicle, tracker and optimiser keep their defaults).
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(ExplorationOptions, tau, margin, column_goals, wall_goals, max_range,
                                                height_fractions)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(ImuOptions, rate, accel_noise_density, gyro_noise_density,
                                                accel_bias_random_walk, gyro_bias_random_walk, accel_initial_bias,
                                                gyro_initial_bias)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(FlyOptions, capture, camera_scale, instances, classes, max_instances,
                                                transit_speed, scan_speed, max_yaw_rate, inflation, explore,
                                                max_exploration_attempts, lidar_ray_stride, scan_lidar_period,
                                                exploration, record_rate,
                                                body_radius, coverage_density, gsd_tolerance, max_blur_px, estimator,
                                                localization, imu, fault_action, fault_hold_seconds, land_speed,
                                                lidar_dropout_start, lidar_dropout_seconds)

// Flies the plan at `plan_dir` (plan.json, paths/<id>.tum) in the site at `site_dir` and writes
// the capture log at `out_dir` (capture.json, frames/, poses.tum, poses_gt.tum, imu.csv,
// lidar/ when enabled, rig.json, body_gt.tum) plus reference.tum (reference camera poses at
// the frame timestamps), reference_body.tum (reference body at record_rate; body_gt.tum is the
// flown body) and flight.json (returned). Throws InputError on bad input.
nlohmann::json RunFly(const FlyOptions& options, const std::filesystem::path& site_dir,
                      const std::filesystem::path& plan_dir, const std::filesystem::path& out_dir);

}  // namespace mavis
