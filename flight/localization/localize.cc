#include "flight/localization/localize.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <optional>
#include <random>

#include <Eigen/SVD>
#include <spdlog/spdlog.h>

#include "capture/rig.h"
#include "capture/trajectory.h"
#include "core/error.h"
#include "core/fs.h"
#include "datasets/mesh_sampling.h"
#include "datasets/point_cloud.h"
#include "datasets/site.h"
#include "flight/control/flight_sim.h"
#include "flight/localization/online_estimator.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

Eigen::Vector3d RandomUnit(std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::Vector3d v;
  do v = Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
  while (v.norm() < 1e-6);
  return v.normalized();
}

Trajectory ToTrajectory(const std::vector<TimedPose>& poses) {
  std::vector<double> times;
  std::vector<Rigid3d> rigids;
  for (const TimedPose& p : poses) {
    if (!times.empty() && p.timestamp <= times.back()) continue;
    times.push_back(p.timestamp);
    rigids.push_back(p.pose);
  }
  return Trajectory(std::move(times), std::move(rigids));
}

}  // namespace

void LocalizationOptions::Check() const {
  eskf.Check();
  map.Check();
  MAVIS_CHECK_INPUT(scan_voxel > 0, "localize options: scan_voxel must be > 0 m, got {}", scan_voxel);
  MAVIS_CHECK_INPUT(max_scan_points >= 10, "localize options: max_scan_points must be >= 10, got {}", max_scan_points);
  MAVIS_CHECK_INPUT(min_range >= 0, "localize options: min_range must be >= 0 m, got {}", min_range);
  MAVIS_CHECK_INPUT(min_correspondences >= 6, "localize options: min_correspondences must be >= 6, got {}",
                    min_correspondences);
  MAVIS_CHECK_INPUT(narrow_step_m > 0 && narrow_step_deg > 0,
                    "localize options: narrow_step_m and narrow_step_deg must be > 0, got {} and {}", narrow_step_m,
                    narrow_step_deg);
  MAVIS_CHECK_INPUT(init_error_m >= 0 && init_error_deg >= 0 && init_error_deg <= 180,
                    "localize options: init_error_m must be >= 0 and init_error_deg in [0, 180], got {} and {}",
                    init_error_m, init_error_deg);
  MAVIS_CHECK_INPUT(init_sigma_m > 0 && init_sigma_deg > 0 && init_sigma_velocity > 0 && init_sigma_gyro_bias > 0 &&
                        init_sigma_accel_bias > 0,
                    "localize options: every init_sigma_* must be > 0");
  MAVIS_CHECK_INPUT(map_density > 0, "localize options: map_density must be > 0, got {}", map_density);
  MAVIS_CHECK_INPUT(settle_seconds >= 0, "localize options: settle_seconds must be >= 0, got {}", settle_seconds);
  MAVIS_CHECK_INPUT(fault_unmatched_seconds > 0, "localize options: fault_unmatched_seconds must be > 0, got {}",
                    fault_unmatched_seconds);
  MAVIS_CHECK_INPUT(fault_min_constraint >= 0 && fault_min_constraint < 1.0 / 3.0,
                    "localize options: fault_min_constraint must be in [0, 1/3), got {}", fault_min_constraint);
  MAVIS_CHECK_INPUT(fault_degenerate_scans >= 1, "localize options: fault_degenerate_scans must be >= 1, got {}",
                    fault_degenerate_scans);
  MAVIS_CHECK_INPUT(fault_position_sigma > 0 && fault_attitude_sigma_deg > 0,
                    "localize options: fault_position_sigma and fault_attitude_sigma_deg must be > 0, got {} and {}",
                    fault_position_sigma, fault_attitude_sigma_deg);
  MAVIS_CHECK_INPUT(fault_correction_m > 0 && fault_correction_deg > 0,
                    "localize options: fault_correction_m and fault_correction_deg must be > 0, got {} and {}",
                    fault_correction_m, fault_correction_deg);
}

Matrix15d InitialCovariance(const LocalizationOptions& o) {
  Eigen::Matrix<double, 15, 1> sigma;
  sigma.segment<3>(kThetaIdx).setConstant(o.init_sigma_deg * M_PI / 180.0);
  sigma.segment<3>(kPosIdx).setConstant(o.init_sigma_m);
  sigma.segment<3>(kVelIdx).setConstant(o.init_sigma_velocity);
  sigma.segment<3>(kGyroBiasIdx).setConstant(o.init_sigma_gyro_bias);
  sigma.segment<3>(kAccelBiasIdx).setConstant(o.init_sigma_accel_bias);
  return sigma.array().square().matrix().asDiagonal();
}

NominalState PerturbInitialState(const NominalState& state, const LocalizationOptions& o) {
  std::mt19937_64 rng(o.seed ^ 0x10ca1u);
  NominalState s = state;
  s.position += RandomUnit(rng) * o.init_error_m;
  s.world_from_body =
      (s.world_from_body * Eigen::Quaterniond(Eigen::AngleAxisd(o.init_error_deg * M_PI / 180.0, RandomUnit(rng))))
          .normalized();
  return s;
}

LocalizationResult Localize(const LocalizationOptions& options, const PlaneMap& map, const std::vector<ImuSample>& imu,
                            const Rigid3d& body_from_lidar, double t0, const NominalState& initial,
                            std::size_t num_scans, const std::function<LidarFrame(std::size_t)>& scan,
                            Progress* progress) {
  options.Check();
  MAVIS_CHECK_INPUT(imu.size() >= 2, "localize: need at least 2 IMU samples, got {}", imu.size());
  MAVIS_CHECK_INPUT(t0 >= imu.front().timestamp - 1e-9 && t0 < imu.back().timestamp,
                    "localize: start time {:.3f} s is outside the IMU data [{:.3f}, {:.3f}] s", t0,
                    imu.front().timestamp, imu.back().timestamp);
  OnlineEstimator estimator(options, map, body_from_lidar, t0, initial);
  LocalizationResult result;
  result.body.push_back({t0, initial.Pose()});
  std::size_t next = 0;  // IMU sample
  auto propagate_to = [&](double t) {
    for (; next < imu.size() && imu[next].timestamp <= t + 1e-12; ++next) {
      const double before = estimator.time();
      estimator.Propagate(imu[next]);
      if (estimator.time() > before) result.body.push_back({estimator.time(), estimator.state().Pose()});
    }
  };
  for (std::size_t k = 0; k < num_scans; ++k) {
    const LidarFrame frame = scan(k);
    if (progress) progress->Add();
    if (frame.end_time <= estimator.time() || frame.end_time > imu.back().timestamp) continue;
    propagate_to(frame.end_time);
    const EskfUpdateStats stats = estimator.Update(frame).eskf;
    result.updates.push_back(stats);
    result.body_updates.push_back({frame.end_time, estimator.state().Pose()});
    if (progress && stats.iterations > 0) {
      progress->SetStatus(fmt::format("pts {} rms {:.3f} m it {}", stats.correspondences, stats.rms_residual,
                                      stats.iterations));
    }
  }
  propagate_to(imu.back().timestamp);
  result.final_state = estimator.state();
  if (!estimator.fault().empty()) result.fault = estimator.fault();
  return result;
}

nlohmann::json TrajectoryMetrics(const std::vector<TimedPose>& reference, const std::vector<TimedPose>& estimate) {
  MAVIS_CHECK_INPUT(reference.size() == estimate.size() && !reference.empty(),
                    "trajectory metrics: need paired non-empty trajectories, got {} and {} poses", reference.size(),
                    estimate.size());
  const TrajectoryError e = CompareTrajectories(reference, estimate);
  // Rotation parts (degrees), as evo's pose_relation angle_deg.
  double ape_rot2 = 0, ape_rot_max = 0, rpe_rot2 = 0;
  std::vector<double> ape;
  for (std::size_t i = 0; i < reference.size(); ++i) {
    const double a = RotationAngleDeg(reference[i].pose.rotation, estimate[i].pose.rotation);
    ape_rot2 += a * a;
    ape_rot_max = std::max(ape_rot_max, a);
    ape.push_back((reference[i].pose.translation - estimate[i].pose.translation).norm());
    if (i + 1 < reference.size()) {
      const Rigid3d dq = reference[i].pose.Inverse() * reference[i + 1].pose;
      const Rigid3d dp = estimate[i].pose.Inverse() * estimate[i + 1].pose;
      const double r = RotationAngleDeg(dq.rotation, dp.rotation);
      rpe_rot2 += r * r;
    }
  }
  // evo_ape --align: the estimate's positions moved by the best rigid fit (Umeyama without
  // scale, via the SVD of the 3×3 cross-covariance) onto the reference, which takes out a
  // prior map's offset from the world.
  Eigen::Vector3d mean_src = Eigen::Vector3d::Zero(), mean_dst = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < reference.size(); ++i) {
    mean_src += estimate[i].pose.translation;
    mean_dst += reference[i].pose.translation;
  }
  mean_src /= static_cast<double>(reference.size());
  mean_dst /= static_cast<double>(reference.size());
  Eigen::Matrix3d cross = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < reference.size(); ++i) {
    cross += (reference[i].pose.translation - mean_dst) * (estimate[i].pose.translation - mean_src).transpose();
  }
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cross, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Vector3d signs(1, 1, (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1);
  const Eigen::Matrix3d align = svd.matrixU() * signs.asDiagonal() * svd.matrixV().transpose();
  double aligned2 = 0;
  for (std::size_t i = 0; i < reference.size(); ++i) {
    aligned2 += (align * (estimate[i].pose.translation - mean_src) + mean_dst - reference[i].pose.translation).squaredNorm();
  }
  const double ape_aligned = std::sqrt(aligned2 / reference.size());
  std::nth_element(ape.begin(), ape.begin() + ape.size() / 2, ape.end());
  const std::size_t pairs = reference.size() > 1 ? reference.size() - 1 : 1;
  return {{"poses", reference.size()},
          {"ape_rmse", e.ape_rmse},
          {"ape_median", ape[ape.size() / 2]},
          {"ape_max", e.ape_max},
          {"ape_rmse_aligned", ape_aligned},
          {"ape_rot_rmse_deg", std::sqrt(ape_rot2 / reference.size())},
          {"ape_rot_max_deg", ape_rot_max},
          {"rpe_rmse", e.rpe_rmse},
          {"rpe_max", e.rpe_max},
          {"rpe_rot_rmse_deg", std::sqrt(rpe_rot2 / pairs)}};
}

std::vector<Eigen::Vector3f> ReadPriorMap(const fs::path& path, double density) {
  MAVIS_CHECK_INPUT(fs::exists(path), "--map {}: no such file or folder", path.string());
  if (fs::is_directory(path)) {
    MAVIS_CHECK_INPUT(fs::is_regular_file(path / "mesh.ply") && fs::is_regular_file(path / "site.json"),
                      "--map {}: a folder must be a site (mesh.ply and site.json)", path.string());
    MeshSamplingOptions sampling;
    sampling.density = density;
    return SampleSite(ReadSite(path), sampling).points;
  }
  return ReadCloud(path).points;
}

nlohmann::json RunLocalization(const LocalizationOptions& options, const fs::path& log_dir, const fs::path& map_path,
                               const fs::path& out_dir) {
  options.Check();
  const auto wall_start = std::chrono::steady_clock::now();
  MAVIS_CHECK_INPUT(fs::is_directory(log_dir), "--log {}: no such folder", log_dir.string());
  MAVIS_CHECK_INPUT(fs::is_regular_file(log_dir / "imu.csv"), "--log {}: no imu.csv (capture without --no-imu)",
                    log_dir.string());
  const CaptureLog log = ReadCaptureLog(log_dir);
  MAVIS_CHECK_INPUT(log.imu.size() >= 2, "{}: needs at least 2 IMU samples, got {}", (log_dir / "imu.csv").string(),
                    log.imu.size());
  MAVIS_CHECK_INPUT(!log.lidar.empty(), "--log {}: no LiDAR frames (lidar/*.ply; capture without --no-lidar)",
                    log_dir.string());
  for (std::size_t i = 1; i < log.imu.size(); ++i) {
    MAVIS_CHECK_INPUT(log.imu[i].timestamp > log.imu[i - 1].timestamp,
                      "{}: timestamps must increase, row {} has {} after {}", (log_dir / "imu.csv").string(), i + 2,
                      log.imu[i].timestamp, log.imu[i - 1].timestamp);
  }
  // The simulator's rig (capture/rig.h) when the log has no rig.json.
  const std::optional<SensorRig> logged_rig = ReadRig(log_dir);
  if (!logged_rig) spdlog::warn("localize: {} has no rig.json, using the simulator's rig (capture/rig.h)", log_dir.string());
  const SensorRig rig = logged_rig.value_or(SensorRig{});
  const Rigid3d body_from_lidar = rig.body_from_lidar, body_from_cam = rig.body_from_cam;
  const fs::path body_gt_path = log_dir / "body_gt.tum";
  std::vector<TimedPose> body_gt;
  if (fs::is_regular_file(body_gt_path)) body_gt = ReadTum(body_gt_path);
  // The initial pose: ground truth when the log has it, else poses.tum (through the rig).
  std::vector<TimedPose> init_source = body_gt;
  if (init_source.size() < 2) {
    init_source.clear();
    for (const CaptureFrame& f : log.frames) init_source.push_back({f.timestamp, f.world_from_cam * body_from_cam.Inverse()});
  }
  MAVIS_CHECK_INPUT(init_source.size() >= 2, "--log {}: needs body_gt.tum or at least 2 frames for the initial pose",
                    log_dir.string());
  const Trajectory init_traj = ToTrajectory(init_source);
  const double t0 = std::max(init_traj.start_time(), log.imu.front().timestamp);
  MAVIS_CHECK_INPUT(t0 < log.imu.back().timestamp, "--log {}: the IMU data ends ({:.3f} s) before the first pose ({:.3f} s)",
                    log_dir.string(), log.imu.back().timestamp, t0);
  NominalState initial;
  const Rigid3d pose0 = init_traj.Sample(t0);
  initial.world_from_body = pose0.rotation;
  initial.position = pose0.translation;
  initial.velocity = init_traj.Velocity(t0);
  initial = PerturbInitialState(initial, options);

  const auto map_start = std::chrono::steady_clock::now();
  const PlaneMap map(ReadPriorMap(map_path, options.map_density), options.map);
  const double map_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - map_start).count();
  spdlog::info("localize: map {} points, {} planar voxels of {} m ({:.1f} s); {} IMU samples, {} LiDAR frames",
               map.num_points(), map.num_planes(), options.map.voxel, map_seconds, log.imu.size(), log.lidar.size());

  Progress progress("localize", static_cast<std::int64_t>(log.lidar.size()));
  const auto filter_start = std::chrono::steady_clock::now();
  const std::clock_t filter_cpu_start = std::clock();
  const LocalizationResult result =
      Localize(options, map, log.imu, body_from_lidar, t0, initial, log.lidar.size(),
               [&](std::size_t k) { return ReadLidarFrame(ResolveInside(log_dir, log.lidar[k], "lidar frame")); },
               &progress);
  progress.Finish();
  const double filter_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - filter_start).count();
  // Process CPU time (all threads): on a loaded machine wall time says little.
  const double filter_cpu_seconds = double(std::clock() - filter_cpu_start) / CLOCKS_PER_SEC;

  std::size_t updated = 0, converged = 0;
  double sum_corr = 0, sum_iter = 0, sum_rms = 0;
  for (const EskfUpdateStats& s : result.updates) {
    if (s.iterations == 0) continue;
    ++updated;
    converged += s.converged;
    sum_corr += s.correspondences;
    sum_iter += s.iterations;
    sum_rms += s.rms_residual;
  }
  MAVIS_CHECK_INPUT(updated > 0, "localize: no LiDAR frame of {} matched the map {} (wrong map, or frames outside the IMU data)",
                    log_dir.string(), map_path.string());

  // Outputs: cameras at the frame timestamps from the causal IMU-rate estimate.
  const Trajectory estimate = ToTrajectory(result.body);
  std::vector<TimedPose> cams, cams_gt, cams_gt_settled, cams_settled;
  for (const CaptureFrame& f : log.frames) {
    if (f.timestamp < estimate.start_time() || f.timestamp > estimate.end_time()) continue;
    const TimedPose cam{f.timestamp, estimate.Sample(f.timestamp) * body_from_cam};
    cams.push_back(cam);
    if (f.world_from_cam_gt) {
      cams_gt.push_back({f.timestamp, *f.world_from_cam_gt});
      if (f.timestamp >= t0 + options.settle_seconds) {
        cams_settled.push_back(cam);
        cams_gt_settled.push_back(cams_gt.back());
      }
    }
  }
  fs::create_directories(out_dir);
  WriteTum(out_dir / "poses_eskf.tum", cams);
  WriteTum(out_dir / "body_eskf.tum", result.body);

  const double flight_seconds = result.body.back().timestamp - result.body.front().timestamp;
  const double total_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  nlohmann::json metrics = {
      {"log", log_dir.string()},
      {"map", map_path.string()},
      {"map_points", map.num_points()},
      {"map_planes", map.num_planes()},
      {"registration",
       {{"scans", log.lidar.size()},
        {"updated", updated},
        {"skipped", log.lidar.size() - updated},  // too few matches, or outside the IMU data
        {"converged_share", double(converged) / updated},
        {"mean_iterations", sum_iter / updated},
        {"mean_correspondences", sum_corr / updated},
        {"mean_rms_residual", sum_rms / updated}}},
      {"time",
       {{"flight_seconds", flight_seconds},
        {"map_seconds", map_seconds},
        {"filter_seconds", filter_seconds},
        {"filter_cpu_seconds", filter_cpu_seconds},
        {"times_real_time_per_cpu", flight_seconds / std::max(filter_cpu_seconds, 1e-9)},
        {"total_seconds", total_seconds},
        {"times_real_time", flight_seconds / std::max(filter_seconds, 1e-9)}}},
      {"final_bias", {{"gyro", {result.final_state.gyro_bias.x(), result.final_state.gyro_bias.y(), result.final_state.gyro_bias.z()}},
                      {"accel", {result.final_state.accel_bias.x(), result.final_state.accel_bias.y(), result.final_state.accel_bias.z()}}}},
      {"options", options}};
  if (!result.fault.empty()) metrics["fault"] = result.fault;
  if (!cams_gt.empty()) {
    metrics["cam"] = TrajectoryMetrics(cams_gt, cams);
    if (!cams_settled.empty()) metrics["cam_settled"] = TrajectoryMetrics(cams_gt_settled, cams_settled);
  }
  if (!body_gt.empty()) {
    std::vector<TimedPose> ref, est;
    for (const TimedPose& g : body_gt) {
      if (g.timestamp < estimate.start_time() || g.timestamp > estimate.end_time()) continue;
      ref.push_back(g);
      est.push_back({g.timestamp, estimate.Sample(g.timestamp)});
    }
    if (!ref.empty()) metrics["body"] = TrajectoryMetrics(ref, est);
  }
  WriteFileAtomic(out_dir / "metrics.json", metrics.dump(2) + "\n");
  if (metrics.contains("body")) {
    spdlog::info("localize: {:.1f} s of flight in {:.1f} s ({:.1f}x real time), body APE RMSE {:.3f} m, {:.2f} deg -> {}",
                 flight_seconds, filter_seconds, flight_seconds / std::max(filter_seconds, 1e-9),
                 metrics["body"]["ape_rmse"].get<double>(), metrics["body"]["ape_rot_rmse_deg"].get<double>(),
                 out_dir.string());
  }
  return metrics;
}

}  // namespace mavis
