// VGICP: the residual's Jacobian against finite differences, recovery of known transforms in a
// synthetic room (floor, four walls, two columns) with noise, serial == parallel, bad options.
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/error.h"
#include "flight/localization/vgicp.h"

namespace mavis {
namespace {

// The room's corner: not on a voxel boundary (a surface on one splits into two thin distributions
// whose nearest-mean matching biases the result by about half the noise, docs/localization.md).
const Eigen::Vector3d kOrigin(0.37, 0.21, 0.13);

// Uniform samples (per m²) of a 12 x 9 x 3 m room's floor and walls and of two 0.6 m square
// columns, each point moved by N(0, sigma) along every axis.
std::vector<Eigen::Vector3f> Room(double density, double sigma, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, sigma);
  std::vector<Eigen::Vector3f> out;
  const auto quad = [&](const Eigen::Vector3d& corner, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
    const int n = static_cast<int>(density * a.cross(b).norm());
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d p = kOrigin + corner + u(rng) * a + u(rng) * b + Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
      out.push_back(p.cast<float>());
    }
  };
  const Eigen::Vector3d ex(12, 0, 0), ey(0, 9, 0), ez(0, 0, 3);
  quad({0, 0, 0}, ex, ey);
  quad({0, 0, 0}, ex, ez);
  quad({0, 9, 0}, ex, ez);
  quad({0, 0, 0}, ey, ez);
  quad({12, 0, 0}, ey, ez);
  for (const Eigen::Vector3d& c : {Eigen::Vector3d(4, 3, 0), Eigen::Vector3d(8, 6.5, 0)}) {
    const Eigen::Vector3d lo = c - Eigen::Vector3d(0.3, 0.3, 0), wx(0.6, 0, 0), wy(0, 0.6, 0);
    quad(lo, wx, ez);
    quad(lo, wy, ez);
    quad(lo + wx, wy, ez);
    quad(lo + wy, wx, ez);
  }
  return out;
}

// A scan: an independent sampling of the room within `range` of the sensor, in the sensor frame.
std::vector<Eigen::Vector3f> Scan(const Rigid3d& world_from_sensor, double range, std::mt19937_64& rng) {
  const Rigid3d sensor_from_world = world_from_sensor.Inverse();
  std::vector<Eigen::Vector3f> out;
  for (const Eigen::Vector3f& p : Room(60, 0.01, rng)) {
    if ((p.cast<double>() - world_from_sensor.translation).norm() < range) out.push_back((sensor_from_world * p.cast<double>()).cast<float>());
  }
  return out;
}

Rigid3d Perturb(const Rigid3d& t, double metres, double degrees, std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  const Eigen::Vector3d axis = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
  const Eigen::Vector3d dir = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
  return {t.rotation * Eigen::Quaterniond(Eigen::AngleAxisd(degrees * M_PI / 180.0, axis)), t.translation + metres * dir};
}

double TranslationError(const Rigid3d& a, const Rigid3d& b) { return (a.translation - b.translation).norm(); }

const Rigid3d kTruth(Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ())), Eigen::Vector3d(5.5, 4.0, 1.4));

TEST(VgicpTest, ResidualJacobianMatchesFiniteDifferences) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n(0.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    const Rigid3d t(Eigen::Quaterniond(Eigen::AngleAxisd(3.0 * n(rng), Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized())),
                    Eigen::Vector3d(n(rng), n(rng), n(rng)) * 5);
    const Eigen::Vector3d p = Eigen::Vector3d(n(rng), n(rng), n(rng)) * 4, mean = Eigen::Vector3d(n(rng), n(rng), n(rng)) * 4;
    Eigen::Matrix<double, 3, 6> j;
    VgicpResidual(mean, t, p, &j);
    const double h = 1e-6;
    for (int k = 0; k < 6; ++k) {
      // T ⊕ δ = (R·Exp(δθ), t + δp), written out independently of the library.
      const auto plus = [&](double s) {
        Eigen::Vector3d dtheta = Eigen::Vector3d::Zero(), dp = Eigen::Vector3d::Zero();
        (k < 3 ? dtheta : dp)(k % 3) = s;
        const Eigen::Quaterniond q = dtheta.norm() > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(dtheta.norm(), dtheta.normalized()))
                                                       : Eigen::Quaterniond::Identity();
        return Rigid3d(t.rotation * q, t.translation + dp);
      };
      const Eigen::Vector3d fd = (VgicpResidual(mean, plus(h), p, nullptr) - VgicpResidual(mean, plus(-h), p, nullptr)) / (2 * h);
      EXPECT_LT((fd - j.col(k)).norm(), 1e-6 * (1 + fd.norm())) << "column " << k << ", trial " << trial;
    }
  }
}

struct Case {
  double metres, degrees;
};

class VgicpRecovery : public ::testing::TestWithParam<VgicpMetric> {};

TEST_P(VgicpRecovery, RecoversKnownTransformsFromNoisyScans) {
  std::mt19937_64 rng(5);
  VgicpOptions options;
  options.metric = GetParam();
  const VgicpTargetMap map(Room(400, 0.005, rng), options);
  for (const Case c : {Case{0.3, 5.0}, Case{0.6, 10.0}}) {
    for (int trial = 0; trial < 3; ++trial) {
      const std::vector<Eigen::Vector3f> scan = Scan(kTruth, 8.0, rng);
      const Rigid3d guess = Perturb(kTruth, c.metres, c.degrees, rng);
      const VgicpResult r = Register(map, scan, guess);
      EXPECT_TRUE(r.converged) << c.metres << " m, " << c.degrees << "°, trial " << trial;
      EXPECT_LT(TranslationError(r.target_from_source, kTruth), 0.01) << c.metres << " m, trial " << trial;
      EXPECT_LT(RotationAngleDeg(r.target_from_source.rotation, kTruth.rotation), 0.1) << c.degrees << "°, trial " << trial;
      EXPECT_GT(r.inlier_ratio, 0.95);
      // Mean dᵀΩd, m²: the points' noise plus the edge and corner voxels (≈ 1.5e-3 here), not a wrong surface.
      EXPECT_LT(r.final_error, 5e-3);
      EXPECT_LE(r.iterations, options.max_iterations);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Metrics, VgicpRecovery, ::testing::Values(VgicpMetric::kDistribution, VgicpMetric::kPointToPlane),
                         [](const auto& info) { return info.param == VgicpMetric::kDistribution ? "Distribution" : "PointToPlane"; });

TEST(VgicpTest, SerialAndParallelGiveTheSameResult) {
  std::mt19937_64 rng(9);
  const std::vector<Eigen::Vector3f> room = Room(400, 0.005, rng);
  const std::vector<Eigen::Vector3f> scan = Scan(kTruth, 8.0, rng);
  const Rigid3d guess = Perturb(kTruth, 0.3, 5.0, rng);
  std::vector<VgicpResult> results;
  for (int threads : {1, 2, 0}) {
    VgicpOptions options;
    options.num_threads = threads;
    results.push_back(Register(VgicpTargetMap(room, options), scan, guess));
  }
  ASSERT_GT(scan.size(), 10 * 256u);  // several chunks per thread
  for (const VgicpResult& r : results) {
    EXPECT_EQ(r.iterations, results[0].iterations);
    EXPECT_EQ(r.correspondences, results[0].correspondences);
    EXPECT_EQ(r.final_error, results[0].final_error);  // bit for bit: the reduction does not depend on the threads
    EXPECT_EQ(r.target_from_source.translation, results[0].target_from_source.translation);
    EXPECT_EQ(r.target_from_source.rotation.coeffs(), results[0].target_from_source.rotation.coeffs());
  }
}

TEST(VgicpTest, BadInputThrows) {
  const auto bad = [](auto edit) {
    VgicpOptions o;
    edit(o);
    return o;
  };
  const VgicpOptions cases[] = {
      bad([](VgicpOptions& o) { o.voxel_size = 0; }),         bad([](VgicpOptions& o) { o.min_voxel_points = 2; }),
      bad([](VgicpOptions& o) { o.lambda = -1; }),            bad([](VgicpOptions& o) { o.lambda = 0; }),
      bad([](VgicpOptions& o) { o.weight = 0; }),             bad([](VgicpOptions& o) { o.num_neighbors = 3; }),
      bad([](VgicpOptions& o) { o.neighbor_radius = 0; }),    bad([](VgicpOptions& o) { o.correspondence_voxels = 27; }),
      bad([](VgicpOptions& o) { o.max_iterations = 0; }),     bad([](VgicpOptions& o) { o.translation_tolerance = 0; }),
      bad([](VgicpOptions& o) { o.rotation_tolerance_deg = -1; }), bad([](VgicpOptions& o) { o.num_threads = -1; }),
  };
  for (const VgicpOptions& o : cases) EXPECT_THROW(o.Check(), InputError);
  VgicpOptions plane;
  plane.metric = VgicpMetric::kPointToPlane;
  plane.lambda = 0;
  EXPECT_NO_THROW(plane.Check());  // λ is not used by point-to-plane
  try {
    bad([](VgicpOptions& o) { o.voxel_size = -2; }).Check();
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("voxel_size"), std::string::npos) << e.what();
  }
  // A map too sparse for any voxel, and a source without a finite point.
  EXPECT_THROW(VgicpTargetMap({Eigen::Vector3f(0, 0, 0)}), InputError);
  std::mt19937_64 rng(1);
  const VgicpTargetMap map(Room(100, 0.005, rng));
  EXPECT_THROW(Register(map, {Eigen::Vector3f::Constant(NAN)}, Rigid3d()), InputError);
}

}  // namespace
}  // namespace mavis
