// Flies a reference trajectory in closed loop (tracker + quadrotor model) and scores it with
// evo's APE and RPE definitions.
#pragma once

#include <functional>
#include <vector>

#include "core/rigid3.h"
#include "datasets/tum.h"
#include "flight/control/quadrotor.h"
#include "flight/control/tracker.h"

namespace mavis {

// The reference at time t (seconds from the start of the flight).
using ReferenceFunction = std::function<ReferenceState(double t)>;

struct FlightRecord {
  std::vector<TimedPose> reference;  // world_from_body, flatness attitude of the reference
  std::vector<TimedPose> flown;
  double max_speed = 0.0;
  double max_acceleration = 0.0;     // of the flown vehicle
};

struct FlightSimOptions {
  double duration = 0.0;       // seconds to fly
  double record_rate = 20.0;   // Hz of the recorded poses
  double settle = 0.0;         // seconds of hover at the end reference appended
  void Check() const;
};

// Starts at rest at reference(0) and flies for duration + settle.
FlightRecord FlyReference(const ReferenceFunction& reference, const QuadrotorParams& quadrotor,
                          const TrackerOptions& tracker, const FlightSimOptions& options);

// Body attitude of a reference state (thrust along a + g, the reference yaw).
Eigen::Quaterniond ReferenceAttitude(const ReferenceState& reference, double gravity);

struct TrajectoryError {
  double ape_rmse = 0.0, ape_max = 0.0;  // translation, metres
  double rpe_rmse = 0.0, rpe_max = 0.0;  // translation of the relative pose per frame
};

// Poses paired by index (same timestamps); APE on positions, RPE with delta = 1 frame:
// E_i = (Q_i⁻¹ Q_{i+1})⁻¹ (P_i⁻¹ P_{i+1}), Q reference, P estimate.
TrajectoryError CompareTrajectories(const std::vector<TimedPose>& reference, const std::vector<TimedPose>& estimate);

}  // namespace mavis
