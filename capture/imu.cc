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

std::vector<ImuSample> SimulateImu(const Trajectory& world_from_body, const ImuOptions& options,
                                   std::vector<ImuBias>* biases) {
  options.Check();
  std::mt19937_64 rng(options.seed ^ 0x1234abcdull);
  std::normal_distribution<double> normal(0.0, 1.0);
  auto gaussian3 = [&](double sigma) -> Eigen::Vector3d { return Eigen::Vector3d(normal(rng), normal(rng), normal(rng)) * sigma; };
  const double dt = 1.0 / options.rate;
  // Discrete-time equivalents of the continuous densities.
  const double accel_sigma = options.accel_noise_density / std::sqrt(dt);
  const double gyro_sigma = options.gyro_noise_density / std::sqrt(dt);
  const double accel_walk = options.accel_bias_random_walk * std::sqrt(dt);
  const double gyro_walk = options.gyro_bias_random_walk * std::sqrt(dt);
  ImuBias bias{gaussian3(options.accel_initial_bias), gaussian3(options.gyro_initial_bias)};
  const Eigen::Vector3d gravity(0, 0, -options.gravity);
  std::vector<ImuSample> samples;
  if (biases) biases->clear();
  const auto first = static_cast<long long>(std::ceil(world_from_body.start_time() * options.rate - 1e-9));
  const auto last = static_cast<long long>(std::floor(world_from_body.end_time() * options.rate + 1e-9));
  for (long long k = first; k <= last; ++k) {
    const double t = k * dt;
    const Eigen::Quaterniond world_from_body_q = world_from_body.Sample(t).rotation;
    ImuSample s;
    s.timestamp = t;
    // Specific force: what the proof mass feels, a − g, so at rest it reads +g upwards.
    s.accel = world_from_body_q.conjugate() * (world_from_body.Acceleration(t) - gravity) + bias.accel +
              gaussian3(accel_sigma);
    s.gyro = world_from_body.AngularVelocity(t) + bias.gyro + gaussian3(gyro_sigma);
    samples.push_back(s);
    if (biases) biases->push_back(bias);
    bias.accel += gaussian3(accel_walk);
    bias.gyro += gaussian3(gyro_walk);
  }
  return samples;
}

}  // namespace mavis
