#include "flight/control/tracker.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace mavis {

void TrackerOptions::Check() const {
  MAVIS_CHECK_INPUT((kp.array() > 0).all() && (kd.array() > 0).all(), "tracker: kp and kd must be positive");
  MAVIS_CHECK_INPUT(max_tilt > 0 && max_tilt < 1.5, "tracker: max_tilt must be in (0, 1.5) rad, got {}", max_tilt);
  MAVIS_CHECK_INPUT(mass > 0 && gravity > 0, "tracker: mass and gravity must be positive");
}

Tracker::Tracker(TrackerOptions options) : options_(options) { options_.Check(); }

void AttitudeFromThrustDirection(const Eigen::Vector3d& z_b, double yaw, double* roll, double* pitch) {
  // x_b lies in the vertical plane of the yaw heading, as in R = Rz(ψ) Ry(θ) Rx(φ).
  const Eigen::Vector3d y_c(-std::sin(yaw), std::cos(yaw), 0.0);
  Eigen::Vector3d x_b = y_c.cross(z_b);
  if (x_b.norm() < 1e-9) x_b = Eigen::Vector3d(std::cos(yaw), std::sin(yaw), 0.0);
  x_b.normalize();
  const Eigen::Vector3d y_b = z_b.cross(x_b);
  // R = [x_b y_b z_b] = Rz(ψ) Ry(θ) Rx(φ): θ = asin(−R20), φ = atan2(R21, R22).
  *pitch = std::asin(std::clamp(-x_b.z(), -1.0, 1.0));
  *roll = std::atan2(y_b.z(), z_b.z());
}

AttitudeCommand Tracker::Command(const QuadrotorState& odom, const ReferenceState& reference,
                                 const Eigen::Vector3d& feedforward_acceleration) const {
  const Eigen::Vector3d e_p = reference.position - odom.position;
  const Eigen::Vector3d e_v = reference.velocity - odom.velocity;
  const Eigen::Vector3d a_c = feedforward_acceleration + options_.kd.cwiseProduct(e_v) + options_.kp.cwiseProduct(e_p);
  Eigen::Vector3d force = options_.mass * (a_c + Eigen::Vector3d(0, 0, options_.gravity)) + options_.drag * odom.velocity;
  // Tilt limit: keep the vertical part, shorten the horizontal one.
  force.z() = std::max(force.z(), 0.1 * options_.mass * options_.gravity);
  const double horizontal = force.head<2>().norm(), max_horizontal = force.z() * std::tan(options_.max_tilt);
  if (horizontal > max_horizontal) force.head<2>() *= max_horizontal / horizontal;
  AttitudeCommand command;
  command.yaw = reference.yaw;
  AttitudeFromThrustDirection(force.normalized(), reference.yaw, &command.roll, &command.pitch);
  // Thrust along the current body axis, so a lagging attitude does not pull the vehicle off.
  const Eigen::Vector3d body_z = RotationFromEuler(odom.roll, odom.pitch, odom.yaw).col(2);
  command.thrust = std::clamp(force.dot(body_z), 0.0, options_.max_thrust_to_weight * options_.mass * options_.gravity);
  return command;
}

}  // namespace mavis
