// IMU simulator: specific force and angular rate in the body frame with white noise, bias
// random walk and gravity, at the sample rate of a real MEMS part.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "capture/trajectory.h"
#include "datasets/capture_log.h"

namespace mavis {

// Defaults: Bosch BMI088 (the IMU of many flight controllers), data sheet BST-BMI088-DS001
// typical values: accelerometer output noise density 175 µg/√Hz, gyroscope rate noise density
// 0.014 °/s/√Hz, gyroscope bias stability 2 °/h. The data sheet gives no bias random walk; the
// values below are the bias-stability figures spread over ~100 s and inflated tenfold for
// temperature drift and vibration, as usual when tuning a VIO filter for such a part.
struct ImuOptions {
  double rate = 200.0;                                    // Hz
  double accel_noise_density = 175e-6 * 9.80665;          // m/s²/√Hz
  double gyro_noise_density = 0.014 * M_PI / 180.0;       // rad/s/√Hz
  double accel_bias_random_walk = 4e-4;                   // m/s³/√Hz
  double gyro_bias_random_walk = 1e-5;                    // rad/s²/√Hz
  double accel_initial_bias = 5e-3 * 9.80665;             // σ of the turn-on bias per axis (5 mg residual after calibration), m/s²
  double gyro_initial_bias = 0.05 * M_PI / 180.0;         // σ per axis (0.05 °/s residual), rad/s
  double gravity = 9.80665;                               // m/s², along −z of the world
  std::uint64_t seed = 0;

  void Check() const;
};

struct ImuBias {
  Eigen::Vector3d accel = Eigen::Vector3d::Zero();
  Eigen::Vector3d gyro = Eigen::Vector3d::Zero();
};

// Samples at k / rate covering the trajectory; `biases` (optional) receives the true bias of each sample.
std::vector<ImuSample> SimulateImu(const Trajectory& world_from_body, const ImuOptions& options,
                                   std::vector<ImuBias>* biases = nullptr);

}  // namespace mavis
