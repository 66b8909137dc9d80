// LiDAR-inertial localisation in the prior map: the ESKF over a capture log's IMU and LiDAR
// frames (`mavis localize`), with evo-style APE/RPE against the log's ground truth.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "capture/lidar.h"
#include "core/log.h"
#include "datasets/capture_log.h"
#include "datasets/tum.h"
#include "flight/localization/eskf.h"
#include "flight/localization/plane_map.h"

namespace mavis {

struct LocalizationOptions {
  EskfOptions eskf;
  PlaneMapOptions map;
  double scan_voxel = 0.2;        // m: a scan is thinned to one point per voxel (sensor frame) before registration
  int max_scan_points = 2000;     // then to at most this many, evenly strided
  double min_range = 0.3;         // m: closer returns (the airframe) are dropped
  int min_correspondences = 50;   // a scan with fewer matched points does not update the filter
  // Outlier gate of an iterate of the update: map.max_residual at the first and while the iterates
  // move, map.min_residual once one moved less than these (then the last ones see no wrong matches).
  double narrow_step_m = 0.02;
  double narrow_step_deg = 0.5;
  bool deskew = true;             // move each point to the scan's end along the IMU-propagated motion
  // Initial state: the log's first body pose (body_gt.tum, else poses.tum through rig.json) and its
  // velocity, then displaced by init_error_m (random direction) and rotated by init_error_deg
  // (random axis), seeded; relocalisation from nothing is not done here.
  double init_error_m = 0.0;
  double init_error_deg = 0.0;
  double init_sigma_m = 0.3;             // prior σ per axis of the initial position, m
  double init_sigma_deg = 5.0;           // of the initial attitude, degrees
  double init_sigma_velocity = 0.2;      // of the initial velocity, m/s
  double init_sigma_gyro_bias = 0.002;   // rad/s (the simulator's turn-on σ is 0.0009)
  double init_sigma_accel_bias = 0.1;    // m/s² (the simulator's turn-on σ is 0.05)
  double map_density = 400.0;   // points per m² when the map is a site folder (its mesh is sampled)
  double settle_seconds = 2.0;  // metrics "settled" leave out this first stretch (convergence from the initial error)
  std::uint64_t seed = 0;
  // Fault bounds of the online estimator (OnlineEstimator::fault): the first crossed is the reason.
  // No scan updated the filter for this long (LiDAR dropout, a map that no longer matches): the
  // IMU alone drifts by ½·δb_a·t², centimetres after a second or two with a converged bias.
  double fault_unmatched_seconds = 1.5;
  // Degenerate geometry: this many consecutive updates whose weakest translation is constrained by
  // fewer than this share of the matches (a corridor along its axis, a single wall).
  double fault_min_constraint = 0.02;
  int fault_degenerate_scans = 10;
  // 1σ of the position (m) or attitude (degrees) above these: the estimate has diverged. Above P₀'s
  // init_sigma_m / init_sigma_deg, so a start within them is no fault.
  double fault_position_sigma = 0.5;
  double fault_attitude_sigma_deg = 10.0;
  // One update moving the state by more (posterior ⊖ prior): the scan and the prediction disagree
  // beyond the registration's capture range (tested from 0.3 m / 5°, converges from 1 m / 15°).
  double fault_correction_m = 0.5;
  double fault_correction_deg = 5.0;

  void Check() const;  // throws InputError naming the field
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(EskfOptions, gravity, gyro_noise_density, accel_noise_density,
                                                gyro_bias_random_walk, accel_bias_random_walk, point_sigma,
                                                max_iterations, epsilon)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(PlaneMapOptions, voxel, min_points, max_planarity, max_residual,
                                                min_residual)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(LocalizationOptions, eskf, map, scan_voxel, max_scan_points, min_range,
                                                min_correspondences, narrow_step_m, narrow_step_deg, deskew, init_error_m, init_error_deg, init_sigma_m,
                                                init_sigma_deg, init_sigma_velocity, init_sigma_gyro_bias,
                                                init_sigma_accel_bias, map_density, settle_seconds, seed,
                                                fault_unmatched_seconds, fault_min_constraint, fault_degenerate_scans,
                                                fault_position_sigma, fault_attitude_sigma_deg, fault_correction_m,
                                                fault_correction_deg)

struct LocalizationResult {
  std::vector<TimedPose> body;          // world_from_body at every IMU sample: the causal estimate
  std::vector<TimedPose> body_updates;  // world_from_body right after each scan's update (scan end time)
  std::vector<EskfUpdateStats> updates; // per scan inside the IMU data (iterations 0: not updated)
  NominalState final_state;
  std::string fault;                    // OnlineEstimator::fault at the end (empty: none)
};

// P₀ from the init_sigma_* options.
Matrix15d InitialCovariance(const LocalizationOptions& options);
// The initial state moved by init_error_m / init_error_deg (seeded directions).
NominalState PerturbInitialState(const NominalState& state, const LocalizationOptions& options);

// Filters from `initial` at time t0 through `imu` (time-ordered) and the LiDAR frames scan(0..num_scans-1)
// (time-ordered, points in the LiDAR frame). Scans ending before t0 or after the last IMU sample are skipped.
LocalizationResult Localize(const LocalizationOptions& options, const PlaneMap& map, const std::vector<ImuSample>& imu,
                            const Rigid3d& body_from_lidar, double t0, const NominalState& initial,
                            std::size_t num_scans, const std::function<LidarFrame(std::size_t)>& scan,
                            Progress* progress = nullptr);

// evo's APE (translation, also after a rigid Umeyama alignment, and rotation angle in degrees) and
// RPE (delta = 1 pose) of poses paired by index.
nlohmann::json TrajectoryMetrics(const std::vector<TimedPose>& reference, const std::vector<TimedPose>& estimate);

// The prior map's points: a .ply/.pcd cloud (map.ply of `mavis survey`) or a site folder
// (mesh.ply + site.json, its surfaces sampled at `density` points/m²).
std::vector<Eigen::Vector3f> ReadPriorMap(const std::filesystem::path& path, double density);

// `mavis localize`: writes out_dir/poses_eskf.tum (world_from_cam at the frame timestamps, a
// drop-in for poses.tum), out_dir/body_eskf.tum (world_from_body at the IMU rate) and
// out_dir/metrics.json (returned: APE/RPE against poses_gt.tum and body_gt.tum when present,
// registration statistics, timings). Throws InputError on a log without imu.csv or LiDAR
// frames, a missing map, or a map that does not overlap the flight.
nlohmann::json RunLocalization(const LocalizationOptions& options, const std::filesystem::path& log_dir,
                               const std::filesystem::path& map_path, const std::filesystem::path& out_dir);

}  // namespace mavis
