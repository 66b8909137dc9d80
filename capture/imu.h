// IMU simulator: specific force and angular rate in the body frame with white noise, bias
// random walk and gravity, at the sample rate of a real MEMS part.
#pragma once

#include <cstdint>
#include <random>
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

// The sensor one sample at a time, for a closed loop that knows the motion only as it happens:
// the true specific force and rate in, the reading (with noise and the drifting bias) out.
class ImuModel {
 public:
  explicit ImuModel(const ImuOptions& options);
  const ImuOptions& options() const { return options_; }
  // The reading at `t` of the true specific force (a − g in the body frame, m/s²) and angular
  // velocity (body frame, rad/s); then the bias walks one sample period.
  ImuSample Measure(double t, const Eigen::Vector3d& specific_force, const Eigen::Vector3d& angular_velocity);
  const ImuBias& bias() const { return bias_; }  // of the next sample

 private:
  Eigen::Vector3d Gaussian3(double sigma);

  ImuOptions options_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  double accel_sigma_, gyro_sigma_, accel_walk_, gyro_walk_;
  ImuBias bias_;
};

// Samples at k / rate covering the trajectory; `biases` (optional) receives the true bias of each sample.
std::vector<ImuSample> SimulateImu(const Trajectory& world_from_body, const ImuOptions& options,
                                   std::vector<ImuBias>* biases = nullptr);

}  // namespace mavis
