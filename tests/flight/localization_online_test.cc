// The online estimator fed sample by sample on the simulated flight of the test hall: it tracks
// the truth within its own covariance, and each fault (LiDAR dropout, degenerate geometry,
// covariance beyond bounds) is raised with its reason.
#include <gtest/gtest.h>

#include "capture/imu.h"
#include "capture/lidar.h"
#include "capture/rig.h"
#include "core/error.h"
#include "datasets/mesh_sampling.h"
#include "flight/localization/online_estimator.h"
#include "tests/flight/localization_scene.h"

namespace mavis {
namespace {

struct Flight {
  Site site = testing::MakeHall();
  double seconds = 8.0;
  Trajectory truth = testing::CircleAroundColumn(seconds);
  std::vector<ImuSample> imu;
  Lidar lidar{site, [] {
                LidarOptions o;
                o.seed = 3;
                return o;
              }()};
  Rigid3d body_from_lidar = BodyFromLidar();
  Trajectory world_from_lidar = truth.Transformed(body_from_lidar);

  Flight() {
    ImuOptions o;  // BMI088 noise and biases
    o.seed = 3;
    imu = SimulateImu(truth, o);
  }
  NominalState Start() const {
    NominalState s;
    s.world_from_body = truth.Sample(0).rotation;
    s.position = truth.Sample(0).translation;
    s.velocity = truth.Velocity(0);
    return s;
  }
};

// The hall's surfaces; as a corridor, only the floor, the roof and the two long walls (y = 0, 12):
// nothing constrains x.
std::vector<Eigen::Vector3f> MapPoints(const Site& site, bool corridor) {
  MeshSamplingOptions sampling;
  sampling.density = 400;
  std::vector<Eigen::Vector3f> points = SampleMesh(site.mesh, sampling).points;
  if (corridor) {
    std::erase_if(points, [](const Eigen::Vector3f& p) {
      return p.z() > 0.01f && p.z() < 4.99f && p.y() > 0.01f && p.y() < 11.99f;
    });
  }
  return points;
}

// Feeds the IMU and a scan every 0.1 s (an empty one inside [dropout_from, dropout_to)) the way
// the flight loop does; calls check(estimator, t) after each scan.
template <typename Fn>
void Fly(const Flight& f, OnlineEstimator& estimator, double dropout_from, double dropout_to, Fn&& check) {
  std::size_t next = 0;
  for (int k = 0; 0.1 * (k + 1) <= f.seconds; ++k) {
    LidarFrame frame = f.lidar.Scan(f.world_from_lidar, 0.1 * k);
    for (; next < f.imu.size() && f.imu[next].timestamp <= frame.end_time + 1e-12; ++next) estimator.Propagate(f.imu[next]);
    if (frame.start_time >= dropout_from && frame.start_time < dropout_to) {
      frame.points.clear();
      frame.times.clear();
    }
    estimator.Update(frame);
    check(estimator, frame.end_time);
  }
}

TEST(OnlineEstimatorTest, TracksTheTruthWithinItsCovariance) {
  const Flight f;
  const PlaneMap map(MapPoints(f.site, false));
  LocalizationOptions options;
  OnlineEstimator estimator(options, map, f.body_from_lidar, 0.0, f.Start());
  double sum2 = 0, max_angle = 0, max_normalised = 0;
  int n = 0;
  Fly(f, estimator, 1e9, 1e9, [&](const OnlineEstimator& e, double t) {
    const Rigid3d truth = f.truth.Sample(t);
    const double error = (e.state().position - truth.translation).norm();
    sum2 += error * error;
    ++n;
    max_angle = std::max(max_angle, RotationAngleDeg(e.state().world_from_body, truth.rotation));
    max_normalised = std::max(max_normalised, error / e.PositionSigma());
  });
  const double rmse = std::sqrt(sum2 / n);
  std::printf("online: APE RMSE %.4f m, max rotation %.3f deg, max error / sigma %.2f, sigma %.4f m\n", rmse, max_angle,
              max_normalised, estimator.PositionSigma());
  EXPECT_LT(rmse, 0.01);
  EXPECT_LT(max_angle, 0.3);
  EXPECT_LT(estimator.PositionSigma(), 0.05);
  EXPECT_LT(max_normalised, 10.0);  // σ is per axis and the map's plane fit is not in it: a loose bound
  EXPECT_TRUE(estimator.fault().empty()) << estimator.fault();
}

TEST(OnlineEstimatorTest, LidarDropoutIsAFault) {
  const Flight f;
  const PlaneMap map(MapPoints(f.site, false));
  LocalizationOptions options;
  OnlineEstimator estimator(options, map, f.body_from_lidar, 0.0, f.Start());
  double first_fault = -1;
  Fly(f, estimator, 3.0, 5.0, [&](const OnlineEstimator& e, double t) {
    if (first_fault < 0 && !e.fault().empty()) first_fault = t;
  });
  ASSERT_FALSE(estimator.fault().empty());
  EXPECT_NE(estimator.fault().find("too few correspondences"), std::string::npos) << estimator.fault();
  // Raised once the dropout outlasted fault_unmatched_seconds, not before.
  EXPECT_GE(first_fault, 3.0 + options.fault_unmatched_seconds);
  EXPECT_LE(first_fault, 3.0 + options.fault_unmatched_seconds + 0.2);
  EXPECT_NEAR(estimator.fault_time(), first_fault, 1e-9);
}

TEST(OnlineEstimatorTest, ACorridorIsDegenerate) {
  const Flight f;
  const PlaneMap map(MapPoints(f.site, true));
  LocalizationOptions options;
  OnlineEstimator estimator(options, map, f.body_from_lidar, 0.0, f.Start());
  Fly(f, estimator, 1e9, 1e9, [](const OnlineEstimator&, double) {});
  EXPECT_NE(estimator.fault().find("degenerate geometry"), std::string::npos) << estimator.fault();
}

TEST(OnlineEstimatorTest, CovarianceBeyondItsBoundIsAFault) {
  const Flight f;
  const PlaneMap map(MapPoints(f.site, false));
  LocalizationOptions options;
  options.fault_unmatched_seconds = 100;  // let the dead reckoning run
  options.fault_position_sigma = 0.02;
  OnlineEstimator estimator(options, map, f.body_from_lidar, 0.0, f.Start());
  Fly(f, estimator, 2.0, 1e9, [](const OnlineEstimator&, double) {});
  EXPECT_NE(estimator.fault().find("covariance beyond bounds"), std::string::npos) << estimator.fault();
  EXPECT_GT(estimator.fault_time(), 2.0);
}

TEST(OnlineEstimatorTest, BadFaultBoundsAreInputErrors) {
  LocalizationOptions options;
  options.fault_min_constraint = 0.5;
  EXPECT_THROW(options.Check(), InputError);
  options = {};
  options.fault_position_sigma = 0;
  EXPECT_THROW(options.Check(), InputError);
}

}  // namespace
}  // namespace mavis
