// Timed poses with interpolation (slerp, cubic Hermite position), so any instant of a flight
// (camera sub-frames, LiDAR points, IMU samples) can be sampled with its derivatives.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "core/rigid3.h"

namespace mavis {

class Trajectory {
 public:
  Trajectory() = default;
  // `world_from_x` at strictly increasing `times`; throws InputError otherwise (or when empty).
  Trajectory(std::vector<double> times, std::vector<Rigid3d> world_from_x);

  bool empty() const { return times_.empty(); }
  double start_time() const { return times_.front(); }
  double end_time() const { return times_.back(); }
  const std::vector<double>& times() const { return times_; }
  const std::vector<Rigid3d>& poses() const { return poses_; }

  // Pose at `t` (clamped to the ends): slerp for rotation, C1 cubic Hermite for position
  // with Catmull-Rom tangents, so velocity is continuous and acceleration finite.
  Rigid3d Sample(double t) const;
  Eigen::Vector3d Velocity(double t) const;      // world frame, m/s
  Eigen::Vector3d Acceleration(double t) const;  // world frame, m/s²
  Eigen::Vector3d AngularVelocity(double t) const;  // in the moving frame x, rad/s

  // The same path with every pose right-multiplied: world_from_y = world_from_x * x_from_y.
  Trajectory Transformed(const Rigid3d& x_from_y) const;

 private:
  std::size_t Segment(double t) const;
  Eigen::Vector3d Tangent(std::size_t i) const;

  std::vector<double> times_;
  std::vector<Rigid3d> poses_;
};

// How a multirotor flies a polyline: per segment a trapezoidal speed profile (stop at each
// corner), body x along the motion and z up, turning in place at corners at `yaw_rate`.
struct WaypointTiming {
  double speed = 1.0;          // cruise speed, m/s
  double acceleration = 1.0;   // m/s²
  double yaw_rate = 0.8;       // rad/s
  double sample_dt = 0.05;     // spacing of the stored poses, s
};
// world_from_body along `points`, starting at `start_time`.
Trajectory TimeWaypoints(const std::vector<Eigen::Vector3d>& points, const WaypointTiming& timing,
                         double start_time = 0.0);

}  // namespace mavis
