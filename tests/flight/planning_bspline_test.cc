#include <cmath>
#include <functional>
#include <random>

#include <gtest/gtest.h>

#include "flight/planning/bspline.h"
#include "flight/planning/lbfgs.h"
#include "flight/planning/trajectory_optimizer.h"

namespace mavis {
namespace {

using Cost = std::function<double(const std::vector<Eigen::Vector3d>&, std::vector<Eigen::Vector3d>*)>;

// Central differences of `cost` against its analytic gradient at q.
void ExpectGradientMatches(const Cost& cost, std::vector<Eigen::Vector3d> q, double tolerance) {
  std::vector<Eigen::Vector3d> g(q.size(), Eigen::Vector3d::Zero());
  cost(q, &g);
  const double h = 1e-6;
  for (std::size_t i = 0; i < q.size(); ++i)
    for (int a = 0; a < 3; ++a) {
      std::vector<Eigen::Vector3d> scratch(q.size(), Eigen::Vector3d::Zero());
      const double x = q[i][a];
      q[i][a] = x + h;
      const double fp = cost(q, &scratch);
      q[i][a] = x - h;
      const double fm = cost(q, &scratch);
      q[i][a] = x;
      const double numeric = (fp - fm) / (2 * h);
      EXPECT_NEAR(g[i][a], numeric, tolerance * std::max(1.0, std::abs(numeric))) << "point " << i << " axis " << a;
    }
}

std::vector<Eigen::Vector3d> RandomControlPoints(int n, double spread, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0, spread);
  std::vector<Eigen::Vector3d> q;
  for (int i = 0; i < n; ++i) q.emplace_back(0.3 * i + noise(rng), noise(rng), 1 + noise(rng));
  return q;
}

TEST(Bspline, EvaluatesPositionAndDerivativesConsistently) {
  const UniformBspline curve(RandomControlPoints(10, 0.2, 1), 0.2);
  EXPECT_NEAR(curve.Duration(), 7 * 0.2, 1e-12);
  const double h = 1e-5;
  for (double t = 0.05; t < curve.Duration() - 0.05; t += 0.13) {
    Eigen::Vector3d p, v, a, j, pp, pm, vp, vm, ap, am;
    curve.Evaluate(t, &p, &v, &a, &j);
    curve.Evaluate(t + h, &pp, &vp, &ap);
    curve.Evaluate(t - h, &pm, &vm, &am);
    EXPECT_LT((v - (pp - pm) / (2 * h)).norm(), 1e-5);
    EXPECT_LT((a - (vp - vm) / (2 * h)).norm(), 1e-4);
    EXPECT_LT((j - (ap - am) / (2 * h)).norm(), 1e-3);
  }
  Eigen::Vector3d q[3];
  const Eigen::Vector3d p0(1, 2, 3), v0(0.5, -0.2, 0.1), a0(0.3, 0.0, -0.4);
  BoundaryControlPoints(p0, v0, a0, 0.25, q);
  const UniformBspline start({q[0], q[1], q[2], Eigen::Vector3d(2, 2, 3)}, 0.25);
  Eigen::Vector3d p, v, a;
  start.Evaluate(0.0, &p, &v, &a);
  EXPECT_LT((p - p0).norm(), 1e-12);
  EXPECT_LT((v - v0).norm(), 1e-12);
  EXPECT_LT((a - a0).norm(), 1e-12);
}

TEST(BsplineCosts, SmoothnessGradientMatchesFiniteDifferences) {
  ExpectGradientMatches([](const auto& q, auto* g) { return SmoothnessCost(q, g); }, RandomControlPoints(9, 0.3, 2),
                        1e-5);
}

TEST(BsplineCosts, FeasibilityGradientMatchesFiniteDifferencesInBothRegimes) {
  const Eigen::Vector3d weights(1.0, 0.7, 0.2);
  // Limits such that some velocities/accelerations/jerks are between c_m and 2c_m, some above.
  for (double spread : {0.05, 0.3}) {
    const auto q = RandomControlPoints(10, spread, 3);
    const Eigen::Vector3d limits(2.0, 6.0, 40.0);
    ExpectGradientMatches([&](const auto& x, auto* g) { return FeasibilityCost(x, 0.15, limits, weights, g); }, q,
                          1e-4);
    std::vector<Eigen::Vector3d> g(q.size(), Eigen::Vector3d::Zero());
    EXPECT_GT(FeasibilityCost(q, 0.15, limits, weights, &g), 0.0);
  }
}

TEST(BsplineCosts, CollisionGradientMatchesFiniteDifferencesInAllPieces) {
  auto q = RandomControlPoints(8, 0.1, 4);
  std::vector<AnchorPair> pairs;
  // d = −0.3 (deep), 0.1 (inside S_f), 0.5 (clear) with S_f = 0.25.
  const double depths[3] = {-0.3, 0.1, 0.5};
  for (int k = 0; k < 3; ++k) {
    const Eigen::Vector3d v = Eigen::Vector3d(0.3, 1.0, -0.2).normalized();
    pairs.push_back({2 + k, q[2 + k] - depths[k] * v, v});
  }
  ExpectGradientMatches([&](const auto& x, auto* g) { return CollisionCost(x, pairs, 0.25, g); }, q, 1e-5);
}

TEST(Lbfgs, MinimisesRosenbrock) {
  auto f = [](const Eigen::VectorXd& x, Eigen::VectorXd* g) {
    double cost = 0;
    g->setZero(x.size());
    for (int i = 0; i + 1 < x.size(); ++i) {
      const double a = x[i + 1] - x[i] * x[i], b = 1 - x[i];
      cost += 100 * a * a + b * b;
      (*g)[i] += -400 * a * x[i] - 2 * b;
      (*g)[i + 1] += 200 * a;
    }
    return cost;
  };
  Eigen::VectorXd x = Eigen::VectorXd::Constant(10, -1.2);
  LbfgsOptions options;
  options.max_iterations = 1000;
  options.cost_tolerance = 0;
  options.gradient_tolerance = 1e-8;
  const LbfgsSummary s = MinimizeLbfgs(f, &x, options);
  EXPECT_LT(s.final_cost, 1e-10);
  EXPECT_LT((x - Eigen::VectorXd::Ones(10)).norm(), 1e-4);
}

TEST(TrajectoryOptimizer, StraightLineWithoutObstacles) {
  VoxelMap map(0.1);
  TrajectoryOptimizer planner;
  UniformBspline traj;
  TrajectoryStats stats;
  TrajectoryStart start;
  start.position = Eigen::Vector3d(0, 0, 1.5);
  ASSERT_TRUE(planner.Plan(map, start, {Eigen::Vector3d(6, 0, 1.5)}, &traj, &stats));
  EXPECT_NEAR(stats.length, 6.0, 0.05);
  EXPECT_LT((traj.Position(traj.Duration()) - Eigen::Vector3d(6, 0, 1.5)).norm(), 1e-9);
  const auto& o = planner.options();
  EXPECT_LE(stats.max_derivatives[0], o.max_velocity * o.feasibility_tolerance + 1e-9);
  EXPECT_LE(stats.max_derivatives[1], o.max_acceleration * o.feasibility_tolerance + 1e-9);
}

TEST(TrajectoryOptimizer, RemovesACollisionWithABox) {
  // A 1 m × 1 m pillar on the straight line, inflated by 0.3 m.
  std::vector<Eigen::Vector3d> points;
  for (double x = 2.5; x <= 3.5; x += 0.05)
    for (double y = -0.5; y <= 0.5; y += 0.05)
      for (double z = 0; z <= 3; z += 0.05) points.emplace_back(x, y, z);
  const VoxelMap map = BuildWorldModel(points, 0.1, 0.3);
  TrajectoryOptimizer planner;
  TrajectoryStart start;
  start.position = Eigen::Vector3d(0, 0.1, 1.5);
  const Eigen::Vector3d goal(6, 0.0, 1.5);
  const UniformBspline initial = planner.InitialTrajectory(start, {goal});
  ASSERT_TRUE(TrajectoryOptimizer::InCollision(map, initial));
  UniformBspline traj;
  TrajectoryStats stats;
  ASSERT_TRUE(planner.Plan(map, start, {goal}, &traj, &stats));
  EXPECT_FALSE(TrajectoryOptimizer::InCollision(map, traj));
  EXPECT_GT(stats.length, 6.0);
  EXPECT_GT(stats.t_astar_ms, 0.0);
  // Clear of the true pillar by more than the inflation minus one voxel.
  for (double t = 0; t <= traj.Duration(); t += 0.01) {
    const Eigen::Vector3d p = traj.Position(t);
    const double dx = std::max({2.5 - p.x(), p.x() - 3.5, 0.0}), dy = std::max({-0.5 - p.y(), p.y() - 0.5, 0.0});
    EXPECT_GT(std::hypot(dx, dy), 0.2) << "t " << t;
  }
}

}  // namespace
}  // namespace mavis
