// Global relocalisation: kidnapped poses in the `small` site recovered from simulated Mid-360
// scans against its mesh-sampled map (known truth), scans that must be rejected (another building,
// pure noise), a repetitive column grid (recovered when one wall stub breaks its symmetry, rejected
// as ambiguous when the hall is symmetric), the same answer for any thread count, bad options and
// inputs refused.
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

// A 40 x 24 x 5 m hall with a 4 x 2 grid of identical columns, 10 m and 8 m apart, centred: the hall
// is the same turned by 180° about its centre. With `stub`, a 6 m wall stub off the west wall breaks that
// (a 3 m one is recovered too, but at fitness margins of 0.008-0.012 over the turned pose, close to
// min_fitness_margin; without a stub the margins are 0.0006-0.0026).
Site GridHall(bool stub) {
  Site site;
  site.preset = "test-grid-hall";
  site.bounds_min = Eigen::Vector3d(0, 0, 0);
  site.bounds_max = Eigen::Vector3d(40, 24, 5);
  site.materials = {testing::SolidMaterial("grey", cv::Scalar(128, 128, 128))};
  testing::AddQuad(site, {0, 0, 0}, {40, 0, 0}, {0, 24, 0}, Label::kGround, -1, 0);
  testing::AddQuad(site, {0, 0, 5}, {0, 24, 0}, {40, 0, 0}, Label::kRoof, -1, 0);
  testing::AddQuad(site, {0, 0, 0}, {0, 0, 5}, {40, 0, 0}, Label::kWall, 10, 0);
  testing::AddQuad(site, {40, 0, 0}, {0, 0, 5}, {0, 24, 0}, Label::kWall, 11, 0);
  testing::AddQuad(site, {40, 24, 0}, {0, 0, 5}, {-40, 0, 0}, Label::kWall, 12, 0);
  testing::AddQuad(site, {0, 24, 0}, {0, 0, 5}, {0, -24, 0}, Label::kWall, 13, 0);
  int id = 1;
  for (const float y : {8.0f, 16.0f}) {
    for (const float x : {5.0f, 15.0f, 25.0f, 35.0f}) testing::AddBoxColumn(site, x, y, 0.6f, 0.6f, 5, id++, 0);
  }
  if (stub) testing::AddBoxColumn(site, 3.0f, 20.0f, 6.0f, 0.2f, 5, id++, 0);
  return site;
}

TEST(RelocalizeGridTest, RepetitiveColumnGrid) {
  MeshSamplingOptions sampling;
  sampling.density = 400;
  LidarOptions lidar_options;
  lidar_options.seed = 11;
  // Poses between the columns, each a column spacing from the next: any yaw, tilted by up to 3°.
  const std::vector<Rigid3d> poses = {
      Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(0.03, Eigen::Vector3d::UnitX())),
              Eigen::Vector3d(10.2, 12.1, 2.0)),
      Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(-2.0, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(-0.05, Eigen::Vector3d::UnitY())),
              Eigen::Vector3d(20.3, 11.8, 2.5)),
      Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ())), Eigen::Vector3d(30.1, 4.0, 1.6)),
  };
  {  // the stub tells the places apart: every pose is recovered
    const Site site = GridHall(true);
    const Relocalizer relocalizer(SampleSite(site, sampling).points);
    const Lidar lidar(site, lidar_options);
    for (std::size_t k = 0; k < poses.size(); ++k) {
      const RelocalizationResult r = relocalizer.Relocalize(Scan(lidar, poses[k], 10.0 * k), GravityIn(poses[k]));
      EXPECT_TRUE(r.accepted) << "pose " << k << ": " << r.reason;
      EXPECT_LT((r.map_from_scan.translation - poses[k].translation).norm(), 0.1) << "pose " << k;
      EXPECT_LT(RotationAngleDeg(r.map_from_scan.rotation, poses[k].rotation), 1.0) << "pose " << k;
      EXPECT_LT(r.second_fitness, r.fitness - relocalizer.options().min_fitness_margin) << "pose " << k;
    }
  }
  {  // symmetric: the pose turned by 180° about the centre fits as well, so no answer may be accepted
    const Site site = GridHall(false);
    const Relocalizer relocalizer(SampleSite(site, sampling).points);
    const Lidar lidar(site, lidar_options);
    for (std::size_t k = 0; k < poses.size(); ++k) {
      const RelocalizationResult r = relocalizer.Relocalize(Scan(lidar, poses[k], 10.0 * k), GravityIn(poses[k]));
      EXPECT_FALSE(r.accepted) << "pose " << k << ": fitness " << r.fitness << " / " << r.second_fitness;
      EXPECT_NE(r.reason.find("ambiguous"), std::string::npos) << "pose " << k << ": " << r.reason;
    }
  }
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
  EXPECT_EQ(results[0].match_score, results[1].match_score);
  EXPECT_EQ(results[0].second_match_score, results[1].second_match_score);
  EXPECT_EQ(results[0].nodes, results[1].nodes);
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
      bad([](RelocalizerOptions& o) { o.grid_resolution = 0; }),
      bad([](RelocalizerOptions& o) { o.grid_sigma = NAN; }),
      bad([](RelocalizerOptions& o) { o.grid_sigma = 10 * o.grid_resolution; }),
      bad([](RelocalizerOptions& o) { o.structure_max_height = o.structure_min_height; }),
      bad([](RelocalizerOptions& o) { o.horizontal_normal_z = 0; }),
      bad([](RelocalizerOptions& o) { o.min_structure_points = 0; }),
      bad([](RelocalizerOptions& o) { o.levels = 0; }),
      bad([](RelocalizerOptions& o) { o.levels = 13; }),
      bad([](RelocalizerOptions& o) { o.scan_min_z = o.scan_max_z; }),
      bad([](RelocalizerOptions& o) { o.max_range = 0.1; }),
      bad([](RelocalizerOptions& o) { o.max_match_points = 5; }),
      bad([](RelocalizerOptions& o) { o.min_score = 1; }),
      bad([](RelocalizerOptions& o) { o.hypotheses = 0; }),
      bad([](RelocalizerOptions& o) { o.distinct_distance = -1; }),
      bad([](RelocalizerOptions& o) { o.distinct_deg = 0; }),
      bad([](RelocalizerOptions& o) { o.z_step = 0; }),
      bad([](RelocalizerOptions& o) { o.vgicp.voxel_size = 0; }),
      bad([](RelocalizerOptions& o) { o.scan_voxel = 0; }),
      bad([](RelocalizerOptions& o) { o.fitness_distance = 0; }),
      bad([](RelocalizerOptions& o) { o.min_fitness = 1.1; }),
      bad([](RelocalizerOptions& o) { o.min_fitness_margin = -0.1; }),
      bad([](RelocalizerOptions& o) { o.min_misfit_ratio = 0.5; }),
  };
  for (std::size_t i = 0; i < cases.size(); ++i) {
    EXPECT_THROW(cases[i].Check(), InputError) << "case " << i;
    EXPECT_THROW(Relocalizer({Eigen::Vector3f::Zero()}, cases[i]), InputError) << "case " << i;
  }
}

}  // namespace
}  // namespace mavis
