#include "flight/control/quadrotor.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace mavis {

void QuadrotorParams::Check() const {
  MAVIS_CHECK_INPUT(mass > 0 && gravity > 0, "quadrotor: mass and gravity must be positive ({}, {})", mass, gravity);
  MAVIS_CHECK_INPUT(max_thrust_to_weight > 1, "quadrotor: max_thrust_to_weight must be > 1, got {}",
                    max_thrust_to_weight);
  MAVIS_CHECK_INPUT(attitude_time_constant > 0 && yaw_time_constant > 0 && thrust_time_constant > 0,
                    "quadrotor: time constants must be positive");
  MAVIS_CHECK_INPUT(drag >= 0 && gust_std >= 0 && gust_time_constant > 0,
                    "quadrotor: drag and gust_std must be >= 0 and gust_time_constant > 0");
  MAVIS_CHECK_INPUT(rate >= 200, "quadrotor: rate must be >= 200 Hz, got {}", rate);
}

Eigen::Matrix3d RotationFromEuler(double roll, double pitch, double yaw) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

Eigen::Quaterniond QuadrotorState::Attitude() const { return Eigen::Quaterniond(RotationFromEuler(roll, pitch, yaw)); }

Quadrotor::Quadrotor(QuadrotorParams params) : params_(params), rng_(params.seed) {
  params_.Check();
  Reset(Eigen::Vector3d::Zero());
}

void Quadrotor::Reset(const Eigen::Vector3d& position, double yaw) {
  state_ = QuadrotorState{};
  state_.position = position;
  state_.yaw = yaw;
  state_.thrust = params_.mass * params_.gravity;
  state_.wind = params_.mean_wind;
}

namespace {

// x = [p v roll pitch yaw thrust]
using Vec10 = Eigen::Matrix<double, 10, 1>;

Vec10 Derivative(const Vec10& x, const AttitudeCommand& c, const Eigen::Vector3d& wind, const QuadrotorParams& p) {
  Vec10 dx;
  const Eigen::Matrix3d r = RotationFromEuler(x[6], x[7], x[8]);
  const Eigen::Vector3d v = x.segment<3>(3);
  dx.segment<3>(0) = v;
  dx.segment<3>(3) = r.col(2) * (x[9] / p.mass) - Eigen::Vector3d(0, 0, p.gravity) - (p.drag / p.mass) * (v - wind);
  dx[6] = (c.roll - x[6]) / p.attitude_time_constant;
  dx[7] = (c.pitch - x[7]) / p.attitude_time_constant;
  dx[8] = std::remainder(c.yaw - x[8], 2 * M_PI) / p.yaw_time_constant;
  dx[9] = (c.thrust - x[9]) / p.thrust_time_constant;
  return dx;
}

}  // namespace

void Quadrotor::Step(const AttitudeCommand& command) {
  AttitudeCommand c = command;
  c.thrust = std::clamp(c.thrust, 0.0, params_.max_thrust_to_weight * params_.mass * params_.gravity);
  const double h = 1.0 / params_.rate;
  Vec10 x;
  x << state_.position, state_.velocity, state_.roll, state_.pitch, state_.yaw, state_.thrust;
  const Vec10 k1 = Derivative(x, c, state_.wind, params_);
  const Vec10 k2 = Derivative(x + 0.5 * h * k1, c, state_.wind, params_);
  const Vec10 k3 = Derivative(x + 0.5 * h * k2, c, state_.wind, params_);
  const Vec10 k4 = Derivative(x + h * k3, c, state_.wind, params_);
  x += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4);
  state_.position = x.segment<3>(0);
  state_.velocity = x.segment<3>(3);
  state_.roll = x[6];
  state_.pitch = x[7];
  state_.yaw = std::remainder(x[8], 2 * M_PI);
  state_.thrust = x[9];
  state_.time += h;
  // Exact discretisation of the Ornstein–Uhlenbeck gusts around the mean wind.
  if (params_.gust_std > 0) {
    const double phi = std::exp(-h / params_.gust_time_constant);
    std::normal_distribution<double> normal(0.0, params_.gust_std * std::sqrt(1 - phi * phi));
    for (int a = 0; a < 3; ++a)
      state_.wind[a] = params_.mean_wind[a] + phi * (state_.wind[a] - params_.mean_wind[a]) + normal(rng_);
  }
}

Eigen::Vector3d Quadrotor::SpecificForce() const {
  const Eigen::Matrix3d r = RotationFromEuler(state_.roll, state_.pitch, state_.yaw);
  const Eigen::Vector3d force = r.col(2) * state_.thrust - params_.drag * (state_.velocity - state_.wind);
  return r.transpose() * force / params_.mass;
}

}  // namespace mavis
