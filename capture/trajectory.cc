#include "capture/trajectory.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace mavis {

Trajectory::Trajectory(std::vector<double> times, std::vector<Rigid3d> world_from_x)
    : times_(std::move(times)), poses_(std::move(world_from_x)) {
  MAVIS_CHECK_INPUT(!times_.empty(), "trajectory: no poses");
  MAVIS_CHECK_INPUT(times_.size() == poses_.size(), "trajectory: {} times but {} poses", times_.size(),
                    poses_.size());
  for (std::size_t i = 0; i < times_.size(); ++i) {
    MAVIS_CHECK_INPUT(std::isfinite(times_[i]) && poses_[i].IsFinite(), "trajectory: pose {} is not finite", i);
    MAVIS_CHECK_INPUT(i == 0 || times_[i] > times_[i - 1],
                      "trajectory: timestamps must increase strictly, pose {} has {} after {}", i, times_[i],
                      times_[i - 1]);
    poses_[i].rotation.normalize();
    // Keep neighbouring quaternions in one hemisphere so slerp takes the short way.
    if (i > 0 && poses_[i].rotation.dot(poses_[i - 1].rotation) < 0) poses_[i].rotation.coeffs() *= -1.0;
  }
}

std::size_t Trajectory::Segment(double t) const {
  if (times_.size() < 2 || t <= times_.front()) return 0;
  if (t >= times_.back()) return times_.size() - 2;
  return static_cast<std::size_t>(std::upper_bound(times_.begin(), times_.end(), t) - times_.begin()) - 1;
}

Eigen::Vector3d Trajectory::Tangent(std::size_t i) const {
  const std::size_t n = times_.size();
  const std::size_t a = i == 0 ? 0 : i - 1;
  const std::size_t b = std::min(n - 1, i + 1);
  if (a == b) return Eigen::Vector3d::Zero();
  return (poses_[b].translation - poses_[a].translation) / (times_[b] - times_[a]);
}

Rigid3d Trajectory::Sample(double t) const {
  if (times_.size() == 1) return poses_.front();
  t = std::clamp(t, times_.front(), times_.back());
  const std::size_t i = Segment(t);
  const double h = times_[i + 1] - times_[i];
  const double s = (t - times_[i]) / h;
  const double s2 = s * s, s3 = s2 * s;
  const Eigen::Vector3d p = (2 * s3 - 3 * s2 + 1) * poses_[i].translation + (s3 - 2 * s2 + s) * h * Tangent(i) +
                            (-2 * s3 + 3 * s2) * poses_[i + 1].translation + (s3 - s2) * h * Tangent(i + 1);
  Rigid3d out;
  out.rotation = poses_[i].rotation.slerp(s, poses_[i + 1].rotation);
  out.translation = p;
  return out;
}

Eigen::Vector3d Trajectory::Velocity(double t) const {
  if (times_.size() == 1 || t < times_.front() || t > times_.back()) return Eigen::Vector3d::Zero();
  const std::size_t i = Segment(t);
  const double h = times_[i + 1] - times_[i];
  const double s = (t - times_[i]) / h;
  const double s2 = s * s;
  return ((6 * s2 - 6 * s) * poses_[i].translation + (3 * s2 - 4 * s + 1) * h * Tangent(i) +
          (-6 * s2 + 6 * s) * poses_[i + 1].translation + (3 * s2 - 2 * s) * h * Tangent(i + 1)) /
         h;
}

Eigen::Vector3d Trajectory::Acceleration(double t) const {
  if (times_.size() == 1 || t < times_.front() || t > times_.back()) return Eigen::Vector3d::Zero();
  const std::size_t i = Segment(t);
  const double h = times_[i + 1] - times_[i];
  const double s = (t - times_[i]) / h;
  return ((12 * s - 6) * poses_[i].translation + (6 * s - 4) * h * Tangent(i) + (-12 * s + 6) * poses_[i + 1].translation +
          (6 * s - 2) * h * Tangent(i + 1)) /
         (h * h);
}

Eigen::Vector3d Trajectory::AngularVelocity(double t) const {
  if (times_.size() == 1 || t < times_.front() || t > times_.back()) return Eigen::Vector3d::Zero();
  // Slerp turns at a constant rate within a segment: the segment's relative rotation over its duration.
  const std::size_t i = Segment(t);
  const Eigen::AngleAxisd delta(poses_[i].rotation.conjugate() * poses_[i + 1].rotation);
  return delta.axis() * delta.angle() / (times_[i + 1] - times_[i]);
}

Trajectory Trajectory::Transformed(const Rigid3d& x_from_y) const {
  std::vector<Rigid3d> poses(poses_.size());
  for (std::size_t i = 0; i < poses.size(); ++i) poses[i] = poses_[i] * x_from_y;
  return Trajectory(times_, std::move(poses));
}

Trajectory TimeWaypoints(const std::vector<Eigen::Vector3d>& points, const WaypointTiming& timing, double start_time) {
  MAVIS_CHECK_INPUT(timing.speed > 0 && timing.acceleration > 0 && timing.yaw_rate > 0 && timing.sample_dt > 0,
                    "waypoint timing: speed, acceleration, yaw_rate and sample_dt must be positive");
  MAVIS_CHECK_INPUT(!points.empty(), "waypoint timing: no waypoints");
  std::vector<double> times;
  std::vector<Rigid3d> poses;
  double t = start_time;
  double yaw = 0.0;
  for (std::size_t i = 0; i + 1 < points.size(); ++i) {
    const Eigen::Vector3d d = points[i + 1] - points[i];
    if (d.head<2>().norm() > 1e-6) { yaw = std::atan2(d.y(), d.x()); break; }
  }
  auto push = [&](const Eigen::Vector3d& p, double heading) {
    poses.emplace_back(Eigen::Quaterniond(Eigen::AngleAxisd(heading, Eigen::Vector3d::UnitZ())), p);
    times.push_back(t);
  };
  push(points.front(), yaw);
  for (std::size_t i = 0; i + 1 < points.size(); ++i) {
    const Eigen::Vector3d a = points[i], d = points[i + 1] - points[i];
    const double length = d.norm();
    if (length < 1e-9) continue;
    // Turn in place towards the new heading (horizontal segments only change yaw).
    if (d.head<2>().norm() > 1e-6) {
      const double target = std::atan2(d.y(), d.x());
      const double turn = std::remainder(target - yaw, 2 * M_PI);
      const int steps = static_cast<int>(std::ceil(std::abs(turn) / timing.yaw_rate / timing.sample_dt));
      for (int k = 1; k <= steps; ++k) {
        t += std::abs(turn) / timing.yaw_rate / steps;
        push(a, yaw + turn * k / steps);
      }
      yaw = target;
    }
    // Trapezoidal (or triangular, on short segments) speed profile from rest to rest.
    const double v = std::min(timing.speed, std::sqrt(length * timing.acceleration));
    const double t_acc = v / timing.acceleration;
    const double d_acc = 0.5 * v * t_acc;
    const double duration = 2 * t_acc + (length - 2 * d_acc) / v;
    const int steps = std::max(2, static_cast<int>(std::ceil(duration / timing.sample_dt)));
    const double t0 = t;
    for (int k = 1; k <= steps; ++k) {
      const double tau = duration * k / steps;
      double s;
      if (tau < t_acc) s = 0.5 * timing.acceleration * tau * tau;
      else if (tau > duration - t_acc) s = length - 0.5 * timing.acceleration * (duration - tau) * (duration - tau);
      else s = d_acc + v * (tau - t_acc);
      t = t0 + tau;
      push(a + d * (std::min(s, length) / length), yaw);
    }
  }
  if (times.size() == 1) {  // a single point: hover for a moment so the trajectory has a span
    t += timing.sample_dt;
    push(points.front(), yaw);
  }
  return Trajectory(std::move(times), std::move(poses));
}

}  // namespace mavis
