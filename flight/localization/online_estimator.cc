#include "flight/localization/online_estimator.h"

#include <algorithm>
#include <cmath>
#include <unordered_set>

#include <Eigen/Eigenvalues>
#include <fmt/format.h>

#include "core/voxel.h"

namespace mavis {
namespace {

Rigid3d Interpolate(const TimedPose& a, const TimedPose& b, double t) {
  const double s = b.timestamp > a.timestamp ? std::clamp((t - a.timestamp) / (b.timestamp - a.timestamp), 0.0, 1.0) : 0.0;
  return {a.pose.rotation.slerp(s, b.pose.rotation), a.pose.translation + s * (b.pose.translation - a.pose.translation)};
}

// Pose at t along time-ordered poses (linear in position, slerp in rotation, clamped at the ends).
Rigid3d SampleAt(const std::vector<TimedPose>& poses, double t) {
  const auto it = std::upper_bound(poses.begin(), poses.end(), t,
                                   [](double value, const TimedPose& p) { return value < p.timestamp; });
  if (it == poses.begin()) return poses.front().pose;
  if (it == poses.end()) return poses.back().pose;
  return Interpolate(*(it - 1), *it, t);
}

// One point per scan_voxel (first come), at least min_range away, then evenly strided.
std::vector<std::size_t> ThinScan(const LidarFrame& frame, const LocalizationOptions& o) {
  std::unordered_set<std::uint64_t> seen;
  seen.reserve(frame.size());
  std::vector<std::size_t> kept;
  const float inv = static_cast<float>(1.0 / o.scan_voxel);
  const float min_range2 = static_cast<float>(o.min_range * o.min_range);
  for (std::size_t i = 0; i < frame.size(); ++i) {
    const Eigen::Vector3f& p = frame.points[i];
    if (!p.allFinite() || p.squaredNorm() < min_range2) continue;
    const Eigen::Vector3f c = (p * inv).array().floor();
    const std::uint64_t key = VoxelKey(std::int64_t(c.x()), std::int64_t(c.y()), std::int64_t(c.z()));
    if (seen.insert(key).second) kept.push_back(i);
  }
  if (kept.size() > static_cast<std::size_t>(o.max_scan_points)) {
    std::vector<std::size_t> strided(o.max_scan_points);
    for (int k = 0; k < o.max_scan_points; ++k) strided[k] = kept[k * kept.size() / o.max_scan_points];
    kept.swap(strided);
  }
  return kept;
}

double LargestSigma(const Eigen::Matrix3d& block) {
  return std::sqrt(std::max(0.0, Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(block).eigenvalues().maxCoeff()));
}

}  // namespace

OnlineEstimator::OnlineEstimator(const LocalizationOptions& options, const PlaneMap& map, const Rigid3d& body_from_lidar,
                                 double t0, const NominalState& initial)
    : options_(options),
      map_(map),
      body_from_lidar_(body_from_lidar),
      filter_(options.eskf, initial, InitialCovariance(options)),
      time_(t0),
      last_matched_time_(t0) {
  options_.Check();
  since_update_.push_back({t0, initial.Pose()});
}

void OnlineEstimator::Propagate(const ImuSample& sample) {
  if (sample.timestamp > time_ + 1e-12) {
    const ImuSample& previous = have_sample_ ? last_ : sample;
    filter_.Propagate(0.5 * (previous.gyro + sample.gyro), 0.5 * (previous.accel + sample.accel),
                      sample.timestamp - time_);
    time_ = sample.timestamp;
    since_update_.push_back({time_, filter_.state().Pose()});
  }
  last_ = sample;
  have_sample_ = true;
}

ScanUpdateStats OnlineEstimator::Update(const LidarFrame& frame) {
  ScanUpdateStats stats;
  stats.time = frame.end_time;
  // A scan ending at an IMU sample may read a hair before it (k/200 s against 0.1·k s).
  if (frame.end_time < time_ - 1e-9) return stats;
  if (have_sample_ && frame.end_time > time_) {  // the rest of the scan on the last sample held (causal: the next one is not here yet)
    filter_.Propagate(last_.gyro, last_.accel, frame.end_time - time_);
    time_ = frame.end_time;
    since_update_.push_back({time_, filter_.state().Pose()});
  }
  const std::vector<std::size_t> kept = ThinScan(frame, options_);
  // Every point in the body frame at the scan's end: body_end_from_body(t_i) · body_from_lidar · p.
  const Rigid3d end_from_world = since_update_.back().pose.Inverse();
  std::vector<Eigen::Vector3d> points;
  points.reserve(kept.size());
  for (std::size_t i : kept) {
    const Eigen::Vector3d in_body = body_from_lidar_ * frame.points[i].cast<double>();
    if (!options_.deskew || frame.times.size() != frame.size()) {
      points.push_back(in_body);
      continue;
    }
    points.push_back(end_from_world * (SampleAt(since_update_, frame.times[i]) * in_body));
  }
  const NominalState prior = filter_.state();
  // Wide gate while the iterates still move (capture of an initial error), the tight one once an
  // iterate moved less than narrow_step_m / narrow_step_deg: the final iterations are not biased
  // by matches with the wrong surface.
  bool first = true;
  Rigid3d last;
  Eigen::Matrix3d normals = Eigen::Matrix3d::Zero();  // Σ n nᵀ of the last linearisation
  stats.eskf = filter_.Update(
      [&](const Rigid3d& world_from_body) {
        const bool settled = !first &&
                             (world_from_body.translation - last.translation).norm() < options_.narrow_step_m &&
                             RotationAngleDeg(world_from_body.rotation, last.rotation) < options_.narrow_step_deg;
        first = false;
        last = world_from_body;
        MeasurementSystem sys =
            map_.Linearize(points, world_from_body, settled ? options_.map.min_residual : options_.map.max_residual);
        sys.provisional = !settled;
        if (sys.count >= options_.min_correspondences) normals = sys.hessian.block<3, 3>(kPosIdx, kPosIdx);
        return sys;
      },
      options_.min_correspondences);
  if (stats.eskf.iterations > 0) {
    // J_δp = n, so the position block of JᵀJ is Σ n nᵀ.
    stats.weakest_constraint =
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(normals).eigenvalues().minCoeff() / stats.eskf.correspondences;
    const ErrorState correction = Difference(filter_.state(), prior);
    stats.correction_m = correction.segment<3>(kPosIdx).norm();
    stats.correction_deg = correction.segment<3>(kThetaIdx).norm() * 180.0 / M_PI;
    last_matched_time_ = frame.end_time;
  }
  since_update_.clear();
  since_update_.push_back({time_, filter_.state().Pose()});
  CheckFaults(stats);
  return stats;
}

double OnlineEstimator::PositionSigma() const { return LargestSigma(covariance().block<3, 3>(kPosIdx, kPosIdx)); }

double OnlineEstimator::AttitudeSigmaDeg() const {
  return LargestSigma(covariance().block<3, 3>(kThetaIdx, kThetaIdx)) * 180.0 / M_PI;
}

void OnlineEstimator::CheckFaults(const ScanUpdateStats& stats) {
  const LocalizationOptions& o = options_;
  if (stats.eskf.iterations > 0)
    degenerate_scans_ = stats.weakest_constraint < o.fault_min_constraint ? degenerate_scans_ + 1 : 0;
  if (!fault_.empty()) return;
  if (stats.time - last_matched_time_ > o.fault_unmatched_seconds) {
    SetFault(fmt::format("too few correspondences: no scan matched the map (>= {}) for {:.2f} s",
                         o.min_correspondences, stats.time - last_matched_time_));
  } else if (degenerate_scans_ >= o.fault_degenerate_scans) {
    SetFault(fmt::format("degenerate geometry: {} scans whose weakest direction holds {:.3f} < {} of the matches",
                         degenerate_scans_, stats.weakest_constraint, o.fault_min_constraint));
  } else if (PositionSigma() > o.fault_position_sigma || AttitudeSigmaDeg() > o.fault_attitude_sigma_deg) {
    SetFault(fmt::format("covariance beyond bounds: position sigma {:.3f} m (max {}), attitude sigma {:.2f} deg (max {})",
                         PositionSigma(), o.fault_position_sigma, AttitudeSigmaDeg(), o.fault_attitude_sigma_deg));
  } else if (stats.correction_m > o.fault_correction_m || stats.correction_deg > o.fault_correction_deg) {
    SetFault(fmt::format("innovation beyond bounds: one update moved the state by {:.3f} m (max {}), {:.2f} deg (max {})",
                         stats.correction_m, o.fault_correction_m, stats.correction_deg, o.fault_correction_deg));
  }
}

void OnlineEstimator::SetFault(std::string reason) {
  fault_ = std::move(reason);
  fault_time_ = time_;
}

}  // namespace mavis
