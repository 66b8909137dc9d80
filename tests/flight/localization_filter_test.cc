// Scan-to-map residuals and the whole filter on a simulated flight in the test hall.
#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "capture/imu.h"
#include "capture/lidar.h"
#include "capture/rig.h"
#include "core/error.h"
#include "datasets/mesh_sampling.h"
#include "flight/localization/localize.h"
#include "tests/flight/localization_scene.h"

namespace mavis {
namespace {

std::vector<Eigen::Vector3f> HallMap() {
  MeshSamplingOptions sampling;
  sampling.density = 400;
  return SampleMesh(testing::MakeHall().mesh, sampling).points;  // every face: the test hall's walls face out
}

Rigid3d Perturbed(const Rigid3d& pose, const Vector6d& d) {
  const double angle = d.head<3>().norm();
  const Eigen::Quaterniond dq =
      angle > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, d.head<3>() / angle)) : Eigen::Quaterniond::Identity();
  return {pose.rotation * dq, pose.translation + d.tail<3>()};
}

TEST(PlaneMapTest, GradientMatchesFiniteDifferencesOfTheCost) {
  const PlaneMap map(HallMap());
  EXPECT_GT(map.num_planes(), 2000u);
  // Points seen from (7, 4, 2), 1-4 m away on the walls' and column's sides, slightly off the truth.
  const Rigid3d world_from_body(Eigen::Quaterniond(Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ())), {7, 4, 2});
  const Lidar lidar(testing::MakeHall());
  const LidarFrame frame = lidar.Scan(Trajectory({0.0, 1.0}, {world_from_body, world_from_body}), 0.0);
  std::vector<Eigen::Vector3d> points;
  for (std::size_t i = 0; i < frame.size(); i += 10) points.push_back(frame.points[i].cast<double>());
  Vector6d offset;
  offset << 0.01, -0.02, 0.015, 0.03, -0.02, 0.01;
  const Rigid3d at = Perturbed(world_from_body, offset);
  const MeasurementSystem sys = map.Linearize(points, at, 0.5);
  ASSERT_GT(sys.count, 500);
  EXPECT_GT(sys.cost / sys.count, 1e-5);  // the offset shows
  const double h = 1e-6;
  for (int j = 0; j < 6; ++j) {
    Vector6d e = Vector6d::Zero();
    e(j) = h;
    const MeasurementSystem plus = map.Linearize(points, Perturbed(at, e), 0.5);
    const MeasurementSystem minus = map.Linearize(points, Perturbed(at, -e), 0.5);
    ASSERT_EQ(plus.count, sys.count);
    ASSERT_EQ(minus.count, sys.count);
    const double numeric = (plus.cost - minus.cost) / (2 * h);
    EXPECT_NEAR(numeric, 2 * sys.gradient(j), 1e-5 * std::max(1.0, std::abs(numeric))) << "coordinate " << j;
  }
  // At the true pose the residuals are the range noise (2 cm) and the plane fit.
  const MeasurementSystem truth = map.Linearize(points, world_from_body, 0.5);
  EXPECT_LT(std::sqrt(truth.cost / truth.count), 0.035);
}

TEST(LocalizeTest, ConvergesFromAnInitialErrorAndStaysWithinCentimetres) {
  const Site site = testing::MakeHall();
  const PlaneMap map(HallMap());
  const double seconds = 12.0;
  const Trajectory truth = testing::CircleAroundColumn(seconds);
  ImuOptions imu_options;  // BMI088 noise and biases
  imu_options.seed = 5;
  const std::vector<ImuSample> imu = SimulateImu(truth, imu_options);
  LidarOptions lidar_options;
  lidar_options.seed = 5;
  const Lidar lidar(site, lidar_options);
  const Rigid3d body_from_lidar = BodyFromLidar();
  const Trajectory world_from_lidar = truth.Transformed(body_from_lidar);
  const std::size_t num_scans = static_cast<std::size_t>(seconds * 10) - 1;

  LocalizationOptions options;
  options.init_error_m = 0.3;
  options.init_error_deg = 5.0;
  options.seed = 11;
  NominalState initial;
  initial.world_from_body = truth.Sample(0).rotation;
  initial.position = truth.Sample(0).translation;
  initial.velocity = truth.Velocity(0);
  initial = PerturbInitialState(initial, options);
  ASSERT_NEAR((initial.position - truth.Sample(0).translation).norm(), 0.3, 1e-9);
  ASSERT_NEAR(RotationAngleDeg(initial.world_from_body, truth.Sample(0).rotation), 5.0, 1e-6);

  const LocalizationResult result =
      Localize(options, map, imu, body_from_lidar, 0.0, initial, num_scans,
               [&](std::size_t k) { return lidar.Scan(world_from_lidar, 0.1 * static_cast<double>(k)); });
  ASSERT_EQ(result.updates.size(), num_scans);
  int updated = 0;
  for (const EskfUpdateStats& s : result.updates) updated += s.iterations > 0;
  EXPECT_EQ(updated, static_cast<int>(num_scans));

  for (const double t : {0.1, 0.5, 1.0, 2.0}) {
    const TimedPose& p = result.body[static_cast<std::size_t>(t * 200)];
    const Rigid3d truth_t = truth.Sample(p.timestamp);
    std::printf("t %.1f s: error %.4f m, %.3f deg\n", p.timestamp, (p.pose.translation - truth_t.translation).norm(),
                RotationAngleDeg(p.pose.rotation, truth_t.rotation));
  }
  double max_settled = 0, max_angle = 0, sum2 = 0;
  int n = 0;
  for (const TimedPose& p : result.body) {
    if (p.timestamp < 2.0) continue;
    const Rigid3d t = truth.Sample(p.timestamp);
    const double e = (p.pose.translation - t.translation).norm();
    max_settled = std::max(max_settled, e);
    max_angle = std::max(max_angle, RotationAngleDeg(p.pose.rotation, t.rotation));
    sum2 += e * e;
    ++n;
  }
  const double rmse = std::sqrt(sum2 / n);
  RecordProperty("ape_rmse_settled_mm", static_cast<int>(rmse * 1000));
  std::printf("settled after 2 s: APE RMSE %.4f m, max %.4f m, max rotation %.3f deg\n", rmse, max_settled, max_angle);
  EXPECT_LT(rmse, 0.03);
  EXPECT_LT(max_settled, 0.06);
  EXPECT_LT(max_angle, 1.0);
}

TEST(LocalizeTest, BadInputsAreInputErrors) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "mavis_localization_test_empty";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  try {
    RunLocalization({}, dir, dir / "map.ply", dir / "out");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("imu.csv"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ReadPriorMap(dir / "missing.ply", 400), InputError);
  EXPECT_THROW(ReadPriorMap(dir, 400), InputError);  // a folder that is not a site
  LocalizationOptions bad;
  bad.eskf.epsilon = 0;
  EXPECT_THROW(bad.Check(), InputError);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mavis
