#include "capture/imu.h"

#include <gtest/gtest.h>

namespace mavis {
namespace {

TEST(ImuTest, AtRestReadsMinusGravityAndZeroRatePlusBias) {
  const Eigen::Quaterniond tilt(Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 2, 0.5).normalized()));
  const Rigid3d pose(tilt, {1, 2, 3});
  const Trajectory still({0.0, 20.0}, {pose, pose});
  ImuOptions options;
  options.seed = 7;
  std::vector<ImuBias> biases;
  const std::vector<ImuSample> samples = SimulateImu(still, options, &biases);
  ASSERT_EQ(samples.size(), 4001u);  // 200 Hz over 20 s, both ends
  Eigen::Vector3d accel = Eigen::Vector3d::Zero(), gyro = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < samples.size(); ++i) {
    accel += samples[i].accel - biases[i].accel;
    gyro += samples[i].gyro - biases[i].gyro;
  }
  accel /= samples.size();
  gyro /= samples.size();
  // Specific force at rest: +g up, i.e. -gravity, seen in the body frame.
  const Eigen::Vector3d expected = tilt.conjugate() * Eigen::Vector3d(0, 0, 9.80665);
  const double accel_sigma = options.accel_noise_density * std::sqrt(options.rate) / std::sqrt(samples.size());
  const double gyro_sigma = options.gyro_noise_density * std::sqrt(options.rate) / std::sqrt(samples.size());
  EXPECT_LT((accel - expected).cwiseAbs().maxCoeff(), 5 * accel_sigma);
  EXPECT_LT(gyro.cwiseAbs().maxCoeff(), 5 * gyro_sigma);
  // The raw readings differ from the truth by the bias, which is small but not zero.
  EXPECT_GT(biases.front().gyro.norm(), 0.0);
  EXPECT_LT(biases.front().accel.norm(), 0.5);
}

TEST(ImuTest, NoiseMatchesTheDensity) {
  const Rigid3d pose;
  ImuOptions options;
  options.accel_bias_random_walk = options.gyro_bias_random_walk = 0;
  options.accel_initial_bias = options.gyro_initial_bias = 0;
  const std::vector<ImuSample> samples = SimulateImu(Trajectory({0.0, 50.0}, {pose, pose}), options);
  double s2 = 0;
  for (const ImuSample& s : samples) s2 += s.gyro.squaredNorm() / 3;
  EXPECT_NEAR(std::sqrt(s2 / samples.size()), options.gyro_noise_density * std::sqrt(options.rate),
              0.03 * options.gyro_noise_density * std::sqrt(options.rate));
}

TEST(ImuTest, ConstantTurnAndAccelerationAreMeasured) {
  // Yawing at 0.5 rad/s while accelerating along world x at 1 m/s².
  std::vector<double> times;
  std::vector<Rigid3d> poses;
  for (int k = 0; k <= 400; ++k) {
    const double t = k * 0.025;
    times.push_back(t);
    poses.emplace_back(Eigen::Quaterniond(Eigen::AngleAxisd(0.5 * t, Eigen::Vector3d::UnitZ())),
                       Eigen::Vector3d(0.5 * t * t, 0, 0));
  }
  ImuOptions options;
  options.accel_noise_density = options.gyro_noise_density = 0;
  options.accel_bias_random_walk = options.gyro_bias_random_walk = 0;
  options.accel_initial_bias = options.gyro_initial_bias = 0;
  const std::vector<ImuSample> samples = SimulateImu(Trajectory(times, poses), options);
  for (std::size_t i = 100; i + 100 < samples.size(); i += 50) {
    const double t = samples[i].timestamp;
    EXPECT_NEAR(samples[i].gyro.z(), 0.5, 1e-6);
    const Eigen::Vector3d expected =
        Eigen::AngleAxisd(-0.5 * t, Eigen::Vector3d::UnitZ()) * Eigen::Vector3d(1.0, 0, 9.80665);
    EXPECT_LT((samples[i].accel - expected).norm(), 1e-3) << "t " << t;
  }
}

}  // namespace
}  // namespace mavis
