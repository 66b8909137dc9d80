// A quadrotor for closed-loop simulation: first-order attitude and thrust response, linear
// drag against the air, thrust limits and Ornstein–Uhlenbeck wind gusts, integrated with RK4.
#pragma once

#include <cstdint>
#include <random>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace mavis {

struct QuadrotorParams {
  double mass = 1.5;                       // kg
  double gravity = 9.81;                   // m/s²
  double max_thrust_to_weight = 2.5;       // thrust limit T_max = ratio·m·g
  double attitude_time_constant = 0.04;    // s, roll and pitch follow their commands
  double yaw_time_constant = 0.15;         // s
  double thrust_time_constant = 0.02;      // s (motor spin-up)
  double drag = 0.3;                       // kg/s, force −drag·(v − wind)
  double gust_std = 0.3;                   // m/s, stationary std of each wind component
  double gust_time_constant = 1.5;         // s, correlation time of the gusts
  Eigen::Vector3d mean_wind = Eigen::Vector3d::Zero();
  double rate = 400.0;                     // Hz, integration rate (>= 200)
  std::uint64_t seed = 1;
  void Check() const;
};

struct QuadrotorState {
  double time = 0.0;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  double roll = 0.0, pitch = 0.0, yaw = 0.0;  // Z-Y-X Euler angles, body to world
  double thrust = 0.0;                        // N along body z
  Eigen::Vector3d wind = Eigen::Vector3d::Zero();
  Eigen::Quaterniond Attitude() const;        // world_from_body
};

struct AttitudeCommand {
  double roll = 0.0, pitch = 0.0, yaw = 0.0;
  double thrust = 0.0;  // N
};

class Quadrotor {
 public:
  explicit Quadrotor(QuadrotorParams params = {});
  const QuadrotorParams& params() const { return params_; }
  const QuadrotorState& state() const { return state_; }
  // Hover at `position`, thrust = m·g.
  void Reset(const Eigen::Vector3d& position, double yaw = 0.0);
  // Advances one integration step 1/rate with the command held.
  void Step(const AttitudeCommand& command);
  // Specific force in the body frame (what an accelerometer reads) at the current state.
  Eigen::Vector3d SpecificForce() const;

 private:
  QuadrotorParams params_;
  QuadrotorState state_;
  std::mt19937_64 rng_;
};

Eigen::Matrix3d RotationFromEuler(double roll, double pitch, double yaw);

}  // namespace mavis
