// Trajectory tracker (paper, Sec. IV-B-3): e_p, e_v → ẍ_c = ẍ_goal + K_d e_v + K_p e_p, then
// roll, pitch and thrust by differential flatness for the reference yaw.
#pragma once

#include <Eigen/Core>

#include "flight/control/quadrotor.h"

namespace mavis {

struct ReferenceState {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  Eigen::Vector3d acceleration = Eigen::Vector3d::Zero();
  double yaw = 0.0;
};

struct TrackerOptions {
  Eigen::Vector3d kp = Eigen::Vector3d(16.0, 16.0, 20.0);  // K_p, 1/s²
  Eigen::Vector3d kd = Eigen::Vector3d(7.0, 7.0, 8.0);     // K_d, 1/s
  double max_tilt = 0.7;           // rad
  double mass = 1.5;               // the controller's model of the vehicle
  double gravity = 9.81;
  double drag = 0.3;               // kg/s, drag compensated with the measured velocity
  double max_thrust_to_weight = 2.5;
  void Check() const;
};

class Tracker {
 public:
  explicit Tracker(TrackerOptions options = {});
  // `feedforward_acceleration` is ẍ_goal, taken a little ahead of `reference` to make up for the
  // attitude lag (the caller evaluates the trajectory at t + attitude time constant).
  AttitudeCommand Command(const QuadrotorState& odom, const ReferenceState& reference,
                          const Eigen::Vector3d& feedforward_acceleration) const;

 private:
  TrackerOptions options_;
};

// Roll and pitch (Z-Y-X) that point the body z axis along `thrust_direction` at `yaw`.
void AttitudeFromThrustDirection(const Eigen::Vector3d& thrust_direction, double yaw, double* roll, double* pitch);

}  // namespace mavis
