#include "capture/imu.h"

#include <cmath>
#include <random>

#include "core/error.h"

namespace mavis {

void ImuOptions::Check() const {
  MAVIS_CHECK_INPUT(rate > 0 && rate <= 10000, "imu options: rate must be in (0, 10000] Hz, got {}", rate);
  MAVIS_CHECK_INPUT(accel_noise_density >= 0 && gyro_noise_density >= 0 && accel_bias_random_walk >= 0 &&
                        gyro_bias_random_walk >= 0 && accel_initial_bias >= 0 && gyro_initial_bias >= 0,
                    "imu options: noise densities, random walks and initial biases must be >= 0");
  MAVIS_CHECK_INPUT(gravity >= 0, "imu options: gravity must be >= 0, got {}", gravity);
}

ImuModel::ImuModel(const ImuOptions& options) : options_(options), rng_(options.seed ^ 0x1234abcdull) {
  options_.Check();
  const double dt = 1.0 / options_.rate;
  // Discrete-time equivalents of the continuous densities.
  accel_sigma_ = options_.accel_noise_density / std::sqrt(dt);
  gyro_sigma_ = options_.gyro_noise_density / std::sqrt(dt);
  accel_walk_ = options_.accel_bias_random_walk * std::sqrt(dt);
  gyro_walk_ = options_.gyro_bias_random_walk * std::sqrt(dt);
  bias_.accel = Gaussian3(options_.accel_initial_bias);
  bias_.gyro = Gaussian3(options_.gyro_initial_bias);
}

Eigen::Vector3d ImuModel::Gaussian3(double sigma) {
  // The one expression SimulateImu always used (its draw order is the compiler's), so logs repeat.
  return Eigen::Vector3d(normal_(rng_), normal_(rng_), normal_(rng_)) * sigma;
}

ImuSample ImuModel::Measure(double t, const Eigen::Vector3d& specific_force, const Eigen::Vector3d& angular_velocity) {
  ImuSample s;
  s.timestamp = t;
  s.accel = specific_force + bias_.accel + Gaussian3(accel_sigma_);
  s.gyro = angular_velocity + bias_.gyro + Gaussian3(gyro_sigma_);
  bias_.accel += Gaussian3(accel_walk_);
  bias_.gyro += Gaussian3(gyro_walk_);
  return s;
}

std::vector<ImuSample> SimulateImu(const Trajectory& world_from_body, const ImuOptions& options,
                                   std::vector<ImuBias>* biases) {
  ImuModel model(options);
  const Eigen::Vector3d gravity(0, 0, -options.gravity);
  const double dt = 1.0 / options.rate;
  std::vector<ImuSample> samples;
  if (biases) biases->clear();
  const auto first = static_cast<long long>(std::ceil(world_from_body.start_time() * options.rate - 1e-9));
  const auto last = static_cast<long long>(std::floor(world_from_body.end_time() * options.rate + 1e-9));
  for (long long k = first; k <= last; ++k) {
    const double t = k * dt;
    const Eigen::Quaterniond world_from_body_q = world_from_body.Sample(t).rotation;
    if (biases) biases->push_back(model.bias());
    // Specific force: what the proof mass feels, a − g, so at rest it reads +g upwards.
    samples.push_back(model.Measure(t, world_from_body_q.conjugate() * (world_from_body.Acceleration(t) - gravity),
                                    world_from_body.AngularVelocity(t)));
  }
  return samples;
}

}  // namespace mavis
