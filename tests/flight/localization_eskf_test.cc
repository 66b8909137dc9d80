// ESKF kinematics: ⊕/⊖, F against finite differences, noise-free propagation against the truth.
#include <random>

#include <gtest/gtest.h>

#include "capture/imu.h"
#include "flight/localization/eskf.h"
#include "tests/flight/localization_scene.h"

namespace mavis {
namespace {

NominalState RandomState(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  auto v3 = [&](double s) -> Eigen::Vector3d { return Eigen::Vector3d(n(rng), n(rng), n(rng)) * s; };
  NominalState x;
  x.world_from_body = Eigen::Quaterniond(Eigen::AngleAxisd(2.0, v3(1).normalized()));
  x.position = v3(3);
  x.velocity = v3(1);
  x.gyro_bias = v3(0.01);
  x.accel_bias = v3(0.1);
  return x;
}

TEST(EskfTest, InjectAndDifferenceAreInverse) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n(0.0, 0.3);
  const NominalState x = RandomState(rng);
  ErrorState d;
  for (int i = 0; i < 15; ++i) d(i) = n(rng);
  const ErrorState back = Difference(Inject(x, d), x);
  EXPECT_LT((back - d).norm(), 1e-12);
}

TEST(EskfTest, TransitionJacobianMatchesFiniteDifferences) {
  std::mt19937_64 rng(7);
  for (double dt : {0.005, 0.1}) {
    const NominalState x = RandomState(rng);
    const Eigen::Vector3d gyro(0.4, -0.8, 1.1), accel(1.5, -0.7, 9.9);
    const Matrix15d f = TransitionJacobian(x, gyro, accel, dt);
    const NominalState y = PropagateNominal(x, gyro, accel, dt, 9.81);
    const double h = 1e-6;
    for (int j = 0; j < 15; ++j) {
      ErrorState e = ErrorState::Zero();
      e(j) = h;
      const ErrorState plus = Difference(PropagateNominal(Inject(x, e), gyro, accel, dt, 9.81), y);
      const ErrorState minus = Difference(PropagateNominal(Inject(x, -e), gyro, accel, dt, 9.81), y);
      const ErrorState numeric = (plus - minus) / (2 * h);
      EXPECT_LT((numeric - f.col(j)).norm(), 1e-6) << "column " << j << " dt " << dt << "\nnumeric "
                                                     << numeric.transpose() << "\nanalytic " << f.col(j).transpose();
    }
  }
}

TEST(EskfTest, NoiseFreePropagationFollowsTheTruth) {
  const Trajectory truth = testing::CircleAroundColumn(10.0);
  ImuOptions imu_options;
  imu_options.accel_noise_density = imu_options.gyro_noise_density = 0;
  imu_options.accel_bias_random_walk = imu_options.gyro_bias_random_walk = 0;
  imu_options.accel_initial_bias = imu_options.gyro_initial_bias = 0;
  const std::vector<ImuSample> imu = SimulateImu(truth, imu_options);
  ASSERT_GT(imu.size(), 1000u);
  NominalState x;
  x.world_from_body = truth.Sample(imu[0].timestamp).rotation;
  x.position = truth.Sample(imu[0].timestamp).translation;
  x.velocity = truth.Velocity(imu[0].timestamp);
  Eskf filter({}, x, Matrix15d::Identity() * 1e-4);
  double max_error = 0, max_angle = 0;
  for (std::size_t k = 1; k < imu.size(); ++k) {
    filter.Propagate(0.5 * (imu[k - 1].gyro + imu[k].gyro), 0.5 * (imu[k - 1].accel + imu[k].accel),
                     imu[k].timestamp - imu[k - 1].timestamp);
    const Rigid3d t = truth.Sample(imu[k].timestamp);
    max_error = std::max(max_error, (filter.state().position - t.translation).norm());
    max_angle = std::max(max_angle, RotationAngleDeg(filter.state().world_from_body, t.rotation));
  }
  // 10 s of dead reckoning: only the discretisations are left. The simulator's attitude is a
  // slerp per 0.05 s knot, its rate piecewise constant; the few 0.001° this leaves tilt gravity
  // by ~1e-3 m/s², which integrates to about a centimetre in 10 s.
  EXPECT_LT(max_error, 0.02);
  EXPECT_LT(max_angle, 0.02);
  // The covariance grew but stays symmetric and positive.
  EXPECT_LT((filter.covariance() - filter.covariance().transpose()).norm(), 1e-12);
  EXPECT_GT(filter.covariance()(kPosIdx, kPosIdx), 1e-4);
}

}  // namespace
}  // namespace mavis
