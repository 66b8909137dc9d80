#include "flight/control/flight_sim.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace mavis {

void FlightSimOptions::Check() const {
  MAVIS_CHECK_INPUT(duration > 0, "flight sim: duration must be positive, got {}", duration);
  MAVIS_CHECK_INPUT(record_rate > 0, "flight sim: record_rate must be positive, got {}", record_rate);
  MAVIS_CHECK_INPUT(settle >= 0, "flight sim: settle must be >= 0, got {}", settle);
}

Eigen::Quaterniond ReferenceAttitude(const ReferenceState& reference, double gravity) {
  const Eigen::Vector3d z = (reference.acceleration + Eigen::Vector3d(0, 0, gravity)).normalized();
  double roll, pitch;
  AttitudeFromThrustDirection(z, reference.yaw, &roll, &pitch);
  return Eigen::Quaterniond(RotationFromEuler(roll, pitch, reference.yaw));
}

FlightRecord FlyReference(const ReferenceFunction& reference, const QuadrotorParams& params,
                          const TrackerOptions& tracker_options, const FlightSimOptions& options) {
  options.Check();
  Quadrotor quad(params);
  const Tracker tracker(tracker_options);
  const ReferenceState r0 = reference(0.0);
  quad.Reset(r0.position, r0.yaw);
  FlightRecord record;
  const double total = options.duration + options.settle;
  const int steps = static_cast<int>(std::ceil(total * params.rate));
  const int record_every = std::max(1, static_cast<int>(std::lround(params.rate / options.record_rate)));
  const double lead = params.attitude_time_constant;
  Eigen::Vector3d last_velocity = quad.state().velocity;
  for (int k = 0; k <= steps; ++k) {
    const double t = k / params.rate;
    const ReferenceState ref = reference(std::min(t, options.duration));
    if (k % record_every == 0) {
      Rigid3d ref_pose, flown_pose;
      ref_pose.rotation = ReferenceAttitude(ref, params.gravity);
      ref_pose.translation = ref.position;
      flown_pose.rotation = quad.state().Attitude();
      flown_pose.translation = quad.state().position;
      record.reference.push_back({t, ref_pose});
      record.flown.push_back({t, flown_pose});
    }
    if (k == steps) break;
    const Eigen::Vector3d ff = reference(std::min(t + lead, options.duration)).acceleration;
    quad.Step(tracker.Command(quad.state(), ref, ff));
    record.max_speed = std::max(record.max_speed, quad.state().velocity.norm());
    record.max_acceleration =
        std::max(record.max_acceleration, ((quad.state().velocity - last_velocity) * params.rate).norm());
    last_velocity = quad.state().velocity;
  }
  return record;
}

TrajectoryError CompareTrajectories(const std::vector<TimedPose>& reference, const std::vector<TimedPose>& estimate) {
  MAVIS_CHECK_INPUT(reference.size() == estimate.size() && !reference.empty(),
                    "trajectory error: need equally long, non-empty trajectories ({} vs {})", reference.size(),
                    estimate.size());
  TrajectoryError e;
  double sum = 0.0;
  for (std::size_t i = 0; i < reference.size(); ++i) {
    const double d = (reference[i].pose.translation - estimate[i].pose.translation).norm();
    sum += d * d;
    e.ape_max = std::max(e.ape_max, d);
  }
  e.ape_rmse = std::sqrt(sum / reference.size());
  sum = 0.0;
  for (std::size_t i = 0; i + 1 < reference.size(); ++i) {
    const Rigid3d dq = reference[i].pose.Inverse() * reference[i + 1].pose;
    const Rigid3d dp = estimate[i].pose.Inverse() * estimate[i + 1].pose;
    const double d = (dq.Inverse() * dp).translation.norm();
    sum += d * d;
    e.rpe_max = std::max(e.rpe_max, d);
  }
  if (reference.size() > 1) e.rpe_rmse = std::sqrt(sum / (reference.size() - 1));
  return e;
}

}  // namespace mavis
