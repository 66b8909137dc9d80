// Global relocalisation: kidnapped poses in the `small` site recovered from simulated Mid-360
// scans against its mesh-sampled map (known truth), scans that must be rejected (another building,
// pure noise), the same answer for any thread count, bad options and inputs refused.
#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "capture/lidar.h"
#include "core/error.h"
#include "core/parallel.h"
#include "datasets/mesh_sampling.h"
#include "datasets/site_generator.h"
#include "flight/localization/relocalize.h"
#include "tests/capture/test_scenes.h"

namespace mavis {
namespace {

constexpr double kDeg = M_PI / 180.0;

// A hovering drone's short local map: `frames` Mid-360 frames of 0.1 s at one pose, sensor frame.
std::vector<Eigen::Vector3f> Scan(const Lidar& lidar, const Rigid3d& world_from_sensor, double t0, int frames = 3) {
  const Trajectory still({t0, t0 + 10.0}, {world_from_sensor, world_from_sensor});
  std::vector<Eigen::Vector3f> out;
  for (int f = 0; f < frames; ++f) {
    const LidarFrame frame = lidar.Scan(still, t0 + 0.1 * f);
    out.insert(out.end(), frame.points.begin(), frame.points.end());
  }
  return out;
}

Eigen::Vector3d GravityIn(const Rigid3d& world_from_sensor) {
  return world_from_sensor.rotation.inverse() * Eigen::Vector3d(0, 0, -1);
}

class RelocalizeTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    SiteOptions site_options;
    site_options.preset = "small";
    site_options.texture_size = 64;
    site_ = new Site(GenerateSite(site_options));
    MeshSamplingOptions sampling;
    sampling.density = 400;
    relocalizer_ = new Relocalizer(SampleSite(*site_, sampling).points);
    LidarOptions lidar_options;
    lidar_options.seed = 3;
    lidar_ = new Lidar(*site_, lidar_options);
  }
  static void TearDownTestSuite() {
    delete lidar_;
    delete relocalizer_;
    delete site_;
  }
  // A pose anywhere in the site's free space (0.8 m clearance), any yaw, tilted by up to 5°.
  static Rigid3d KidnappedPose(std::mt19937_64& rng) {
    std::uniform_real_distribution<double> ux(0.5, 15.5), uy(0.5, 11.5), uz(1.2, 2.8), uyaw(-M_PI, M_PI), utilt(-5 * kDeg, 5 * kDeg);
    Eigen::Vector3d p;
    do {
      p = {ux(rng), uy(rng), uz(rng)};
    } while (lidar_->raycaster().Clearance(p, 1.0) < 0.8);
    const Eigen::Quaterniond q(Eigen::AngleAxisd(uyaw(rng), Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(utilt(rng), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(utilt(rng), Eigen::Vector3d::UnitX()));
    return {q, p};
  }
  static Site* site_;
  static Relocalizer* relocalizer_;
  static Lidar* lidar_;
};
Site* RelocalizeTest::site_ = nullptr;
Relocalizer* RelocalizeTest::relocalizer_ = nullptr;
Lidar* RelocalizeTest::lidar_ = nullptr;

TEST_F(RelocalizeTest, RecoversKidnappedPoses) {
  std::mt19937_64 rng(17);
  for (int trial = 0; trial < 4; ++trial) {
    const Rigid3d truth = KidnappedPose(rng);
    const RelocalizationResult r = relocalizer_->Relocalize(Scan(*lidar_, truth, 10.0 * trial), GravityIn(truth));
    EXPECT_TRUE(r.accepted) << "trial " << trial << ": " << r.reason;
    EXPECT_LT((r.map_from_scan.translation - truth.translation).norm(), 0.1) << "trial " << trial;
    EXPECT_LT(RotationAngleDeg(r.map_from_scan.rotation, truth.rotation), 1.0) << "trial " << trial;
    EXPECT_GE(r.fitness, relocalizer_->options().min_fitness);
    EXPECT_EQ(r.reason, "accepted");
  }
}

TEST_F(RelocalizeTest, RejectsScansThatDoNotBelongToTheMap) {
  // Another building: the capture tests' 20 x 12 x 5 m hall with one column.
  const Site hall = testing::MakeHall();
  const Lidar hall_lidar(hall, LidarOptions{});
  const Rigid3d in_hall(Eigen::Quaterniond(Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ())), Eigen::Vector3d(6.0, 4.0, 2.0));
  const RelocalizationResult other = relocalizer_->Relocalize(Scan(hall_lidar, in_hall, 0.0), GravityIn(in_hall));
  EXPECT_FALSE(other.accepted) << "fitness " << other.fitness;
  EXPECT_NE(other.reason, "accepted");
  // Pure noise: points uniform in a 10 m cube around the sensor.
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<float> u(-10.0f, 10.0f);
  std::vector<Eigen::Vector3f> noise(20000);
  for (Eigen::Vector3f& p : noise) p = {u(rng), u(rng), u(rng)};
  const RelocalizationResult random = relocalizer_->Relocalize(noise, Eigen::Vector3d(0, 0, -1));
  EXPECT_FALSE(random.accepted) << "fitness " << random.fitness;
}

TEST_F(RelocalizeTest, SameResultForAnyThreadCount) {
  std::mt19937_64 rng(23);
  const Rigid3d truth = KidnappedPose(rng);
  const std::vector<Eigen::Vector3f> scan = Scan(*lidar_, truth, 100.0);
  std::vector<RelocalizationResult> results;
  for (const int threads : {1, 2}) {
    SetNumThreads(threads);
    results.push_back(relocalizer_->Relocalize(scan, GravityIn(truth)));
  }
  SetNumThreads(0);
  EXPECT_EQ(results[0].map_from_scan.translation, results[1].map_from_scan.translation);
  EXPECT_EQ(results[0].map_from_scan.rotation.coeffs(), results[1].map_from_scan.rotation.coeffs());
  EXPECT_EQ(results[0].fitness, results[1].fitness);
  EXPECT_EQ(results[0].votes, results[1].votes);
  EXPECT_EQ(results[0].inliers, results[1].inliers);
}

TEST_F(RelocalizeTest, BadInputThrows) {
  EXPECT_THROW(relocalizer_->Relocalize({}, Eigen::Vector3d(0, 0, -1)), InputError);
  EXPECT_THROW(relocalizer_->Relocalize({Eigen::Vector3f::Constant(NAN)}, Eigen::Vector3d(0, 0, -1)), InputError);
  EXPECT_THROW(relocalizer_->Relocalize({Eigen::Vector3f(1, 2, 3)}, Eigen::Vector3d::Zero()), InputError);
  EXPECT_THROW(relocalizer_->Relocalize({Eigen::Vector3f(1, 2, 3)}, Eigen::Vector3d(NAN, 0, -1)), InputError);
  EXPECT_THROW(Relocalizer(std::vector<Eigen::Vector3f>(10, Eigen::Vector3f::Zero())), InputError);
}

TEST(RelocalizerOptionsTest, BadOptionsThrow) {
  const auto bad = [](auto edit) {
    RelocalizerOptions o;
    edit(o);
    return o;
  };
  EXPECT_NO_THROW(RelocalizerOptions{}.Check());
  const std::vector<RelocalizerOptions> cases = {
      bad([](RelocalizerOptions& o) { o.feature_voxel = 0; }),
      bad([](RelocalizerOptions& o) { o.normal_radius = 0.2; }),  // below the voxel
      bad([](RelocalizerOptions& o) { o.feature_radius = o.normal_radius; }),
      bad([](RelocalizerOptions& o) { o.max_planar_share = 1.5; }),
      bad([](RelocalizerOptions& o) { o.max_scan_features = 2; }),
      bad([](RelocalizerOptions& o) { o.feature_neighbors = 0; }),
      bad([](RelocalizerOptions& o) { o.feature_search_epsilon = -1; }),
      bad([](RelocalizerOptions& o) { o.max_normal_z_difference = -0.1; }),
      bad([](RelocalizerOptions& o) { o.yaw_step_deg = 0; }),
      bad([](RelocalizerOptions& o) { o.normal_yaw_tolerance_deg = 0; }),
      bad([](RelocalizerOptions& o) { o.max_vote_normal_z = 1; }),
      bad([](RelocalizerOptions& o) { o.vote_cell = 0.01; }),
      bad([](RelocalizerOptions& o) { o.inlier_distance = NAN; }),
      bad([](RelocalizerOptions& o) { o.candidates = 0; }),
      bad([](RelocalizerOptions& o) { o.hypotheses = o.candidates + 1; }),
      bad([](RelocalizerOptions& o) { o.coarse_fitness_distance = 0; }),
      bad([](RelocalizerOptions& o) { o.distinct_distance = -1; }),
      bad([](RelocalizerOptions& o) { o.distinct_deg = 0; }),
      bad([](RelocalizerOptions& o) { o.vgicp.voxel_size = 0; }),
      bad([](RelocalizerOptions& o) { o.scan_voxel = 0; }),
      bad([](RelocalizerOptions& o) { o.fitness_distance = 0; }),
      bad([](RelocalizerOptions& o) { o.min_fitness = 1.1; }),
      bad([](RelocalizerOptions& o) { o.min_fitness_margin = -0.1; }),
  };
  for (std::size_t i = 0; i < cases.size(); ++i) {
    EXPECT_THROW(cases[i].Check(), InputError) << "case " << i;
    EXPECT_THROW(Relocalizer({Eigen::Vector3f::Zero()}, cases[i]), InputError) << "case " << i;
  }
}

}  // namespace
}  // namespace mavis
