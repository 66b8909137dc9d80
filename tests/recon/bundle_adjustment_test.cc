#include <gtest/gtest.h>

#include <algorithm>
#include <tuple>

#include "core/error.h"

#include "recon/cost_functions.h"
#include "recon/pose_refinement.h"
#include "recon/synthetic.h"

namespace mavis {
namespace {

struct PoseErrors {
  double median_m, p95_m, median_deg, p95_deg;
};

double Percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(q * v.size()))];
}

PoseErrors Errors(const Reconstruction& rec, const std::vector<Rigid3d>& truth, bool only_refined) {
  std::vector<double> m, d;
  for (std::size_t i = 0; i < rec.images.size(); ++i) {
    if (only_refined && !rec.images[i].refined) continue;
    m.push_back((rec.Centre(static_cast<int>(i)) - truth[i].Inverse().translation).norm());
    d.push_back(RotationAngleDeg(rec.images[i].cam_from_world.rotation, truth[i].rotation));
  }
  return {Percentile(m, 0.5), Percentile(m, 0.95), Percentile(d, 0.5), Percentile(d, 0.95)};
}

// Analytic (autodiff) Jacobians against central differences in the ambient parameters.
void ExpectJacobiansMatch(const ceres::CostFunction& cost, std::vector<std::vector<double>> params) {
  const int n_res = cost.num_residuals();
  const std::vector<int32_t>& sizes = cost.parameter_block_sizes();
  std::vector<const double*> ptrs;
  for (auto& p : params) ptrs.push_back(p.data());
  std::vector<std::vector<double>> jac(params.size());
  std::vector<double*> jptrs;
  for (std::size_t b = 0; b < params.size(); ++b) {
    jac[b].resize(n_res * sizes[b]);
    jptrs.push_back(jac[b].data());
  }
  std::vector<double> r(n_res), rp(n_res), rm(n_res);
  ASSERT_TRUE(cost.Evaluate(ptrs.data(), r.data(), jptrs.data()));
  for (std::size_t b = 0; b < params.size(); ++b) {
    for (int k = 0; k < sizes[b]; ++k) {
      const double h = 1e-6 * std::max(1.0, std::abs(params[b][k]));
      const double saved = params[b][k];
      params[b][k] = saved + h;
      ASSERT_TRUE(cost.Evaluate(ptrs.data(), rp.data(), nullptr));
      params[b][k] = saved - h;
      ASSERT_TRUE(cost.Evaluate(ptrs.data(), rm.data(), nullptr));
      params[b][k] = saved;
      for (int i = 0; i < n_res; ++i) {
        const double numeric = (rp[i] - rm[i]) / (2 * h);
        const double analytic = jac[b][i * sizes[b] + k];
        EXPECT_NEAR(analytic, numeric, 1e-5 * std::max(1.0, std::abs(numeric)))
            << "block " << b << " parameter " << k << " residual " << i;
      }
    }
  }
}

TEST(BundleAdjustmentCosts, JacobiansMatchFiniteDifferences) {
  const Camera camera = Camera::OpenCV(640, 480, 480, 470, 321, 238, -0.12, 0.03, 4e-4, -3e-4, 0.002);
  std::vector<double> intr{camera.fx(), camera.fy(), camera.cx(), camera.cy()};
  for (double d : camera.distortion()) intr.push_back(d);
  const Eigen::Quaterniond rot(Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.2, 1.0, -0.4).normalized()));
  const std::vector<double> pose{rot.w(), rot.x(), rot.y(), rot.z(), 0.2, -0.1, 2.5};
  const std::vector<double> x{0.3, 0.4, 0.5};

  std::unique_ptr<ceres::CostFunction> reprojection(ReprojectionCost::Create(300.0, 200.0, false));
  ExpectJacobiansMatch(*reprojection, {pose, x, intr});
  std::unique_ptr<ceres::CostFunction> single(ReprojectionCost::Create(300.0, 200.0, true));
  ExpectJacobiansMatch(*single, {pose, x, intr});

  const Eigen::Quaterniond prior_rot(Eigen::AngleAxisd(0.28, Eigen::Vector3d(0.25, 1.0, -0.35).normalized()));
  const double prior_q[4] = {prior_rot.w(), prior_rot.x(), prior_rot.y(), prior_rot.z()};
  const double centre[3] = {1.0, 2.0, 3.0};
  std::unique_ptr<ceres::CostFunction> prior(PosePriorCost::Create(prior_q, centre, 0.01, 0.03));
  ExpectJacobiansMatch(*prior, {pose});
}

TEST(BundleAdjustment, RecoversPosesFromFiveCentimetreOneDegreePriors) {
  SyntheticSceneOptions o;
  // Scale and gauge come only from the priors: with 240 frames their average pins the global
  // rotation to a few hundredths of a degree (with ~100 frames it alone would be ~0.1°).
  o.rings = 5;
  o.cameras_per_ring = 48;
  o.num_points = 1000;
  o.num_floor_points = 1000;
  SyntheticScene scene = MakeSyntheticScene(o);
  Reconstruction& rec = scene.reconstruction;
  const PoseErrors before = Errors(rec, scene.true_cam_from_world, false);

  PoseRefinementOptions options;
  const PoseRefinementResult result = RefinePoses(options, rec);
  const PoseErrors after = Errors(rec, scene.true_cam_from_world, false);
  std::printf("prior    median %.4f m %.3f deg, p95 %.4f m %.3f deg\n", before.median_m, before.median_deg,
              before.p95_m, before.p95_deg);
  std::printf("refined  median %.4f m %.3f deg, p95 %.4f m %.3f deg; reprojection mean %.3f px\n", after.median_m,
              after.median_deg, after.p95_m, after.p95_deg, result.reprojection.mean);
  {
    // Diagnostic: the common rotation offset (the gauge the priors fix) and the errors without it.
    Eigen::Vector4d acc = Eigen::Vector4d::Zero();
    for (std::size_t i = 0; i < rec.images.size(); ++i) {
      Eigen::Quaterniond d = scene.true_cam_from_world[i].rotation.conjugate() * rec.images[i].cam_from_world.rotation;
      if (d.w() < 0) d.coeffs() *= -1;
      acc += d.coeffs();
    }
    Eigen::Quaterniond mean(acc.normalized());
    std::printf("common rotation offset %.4f deg\n", RotationAngleDeg(mean, Eigen::Quaterniond::Identity()));
  }
  EXPECT_EQ(result.unrefined, 0);
  EXPECT_LT(after.median_m, 0.01);
  EXPECT_LT(after.median_deg, 0.1);
  EXPECT_LT(after.p95_m, 0.03);
  EXPECT_LT(after.p95_deg, 0.3);
  EXPECT_LT(result.reprojection.mean, 0.5);
}

TEST(BundleAdjustment, RefinesFocalAndDistortion) {
  SyntheticSceneOptions o;
  o.rings = 3;
  o.cameras_per_ring = 30;
  o.num_points = 800;
  o.num_floor_points = 800;
  o.position_noise = 0.01;
  o.rotation_noise_deg = 0.2;
  SyntheticScene scene = MakeSyntheticScene(o);
  Reconstruction& rec = scene.reconstruction;
  rec.camera.params[0] *= 1.01;  // fx
  rec.camera.params[1] *= 1.01;  // fy
  rec.camera.params[4] = -0.08;  // k1
  PoseRefinementOptions options;
  options.bundle_adjustment.prior_position_sigma = 0.01;
  options.bundle_adjustment.prior_rotation_sigma_deg = 0.2;
  options.bundle_adjustment.refine_focal = true;
  options.bundle_adjustment.refine_distortion = true;
  const PoseRefinementResult result = RefinePoses(options, rec);
  EXPECT_NEAR(rec.camera.fx() / o.camera.fx(), 1.0, 2e-3);
  EXPECT_NEAR(rec.camera.params[4], o.camera.params[4], 5e-3);
  EXPECT_EQ(rec.camera.params[2], o.camera.params[2]);  // the principal point stayed fixed
  EXPECT_LT(result.reprojection.mean, 0.5);
}

TEST(BundleAdjustment, AutoPicksTheSolverBySizeAndChecksItsOptions) {
  BundleAdjustmentOptions o;
  EXPECT_EQ(o.linear_solver, "auto");
  EXPECT_EQ(ChooseLinearSolver(o, o.auto_iterative_images), "sparse_schur");
  EXPECT_EQ(ChooseLinearSolver(o, o.auto_iterative_images + 1), "iterative_schur");
  o.linear_solver = "sparse_normal_cholesky";
  EXPECT_EQ(ChooseLinearSolver(o, 100000), "sparse_normal_cholesky");
  o.linear_solver = "dense_qr";
  EXPECT_THROW(o.Check(), InputError);
  o.linear_solver = "iterative_schur";
  o.preconditioner = "jacobi";
  EXPECT_THROW(o.Check(), InputError);
  o.preconditioner = "cluster_jacobi";
  EXPECT_NO_THROW(o.Check());
}

// The solvers auto chooses between (and cluster_jacobi) reach the same poses; the pose tolerance
// stops each round once the poses settle, long before Ceres' function tolerance would.
TEST(BundleAdjustment, IterativeSchurAgreesWithSparseSchur) {
  SyntheticSceneOptions o;
  o.rings = 3;
  o.cameras_per_ring = 30;
  o.num_points = 800;
  o.num_floor_points = 800;
  std::vector<std::vector<Rigid3d>> poses;
  std::vector<int> iterations;
  for (const auto& [solver, preconditioner, tolerance] :
       {std::tuple<const char*, const char*, double>{"sparse_schur", "schur_jacobi", 0.0},
        {"sparse_schur", "schur_jacobi", 1e-3},
        {"iterative_schur", "schur_jacobi", 1e-3},
        {"iterative_schur", "cluster_jacobi", 1e-3}}) {
    SyntheticScene scene = MakeSyntheticScene(o);
    PoseRefinementOptions options;
    options.bundle_adjustment.linear_solver = solver;
    options.bundle_adjustment.preconditioner = preconditioner;
    options.bundle_adjustment.pose_tolerance = tolerance;
    const PoseRefinementResult result = RefinePoses(options, scene.reconstruction);
    const PoseErrors e = Errors(scene.reconstruction, scene.true_cam_from_world, false);
    int its = 0;
    for (const BundleAdjustmentSummary& r : result.rounds) {
      its += r.iterations;
      EXPECT_TRUE(r.usable);
      EXPECT_EQ(r.solver.rfind(solver, 0), 0u) << r.solver;
      if (tolerance > 0) {
        EXPECT_NE(r.termination, "failure");
      }
    }
    std::printf("%s/%s, pose tolerance %g: %d iterations in %zu rounds, median %.4f m %.3f deg\n", solver,
                preconditioner, tolerance, its, result.rounds.size(), e.median_m, e.median_deg);
    EXPECT_EQ(result.unrefined, 0);
    EXPECT_LT(e.median_m, 0.01);
    EXPECT_LT(e.median_deg, 0.15);
    std::vector<Rigid3d> p;
    for (const RefineImage& im : scene.reconstruction.images) p.push_back(im.cam_from_world);
    poses.push_back(std::move(p));
    iterations.push_back(its);
  }
  EXPECT_LE(iterations[1], iterations[0]);
  for (std::size_t k = 1; k < poses.size(); ++k) {
    double move = 0, turn = 0;
    for (std::size_t i = 0; i < poses[0].size(); ++i) {
      move = std::max(move, (poses[k][i].Inverse().translation - poses[0][i].Inverse().translation).norm());
      turn = std::max(turn, RotationAngleDeg(poses[k][i].rotation, poses[0][i].rotation));
    }
    std::printf("run %zu: at most %.3f mm / %.4f deg from the converged sparse_schur run\n", k, 1e3 * move, turn);
    EXPECT_LT(move, 5e-4);
    EXPECT_LT(turn, 5e-3);
  }
}

TEST(PoseRefinement, AdjustedPointsCoverEveryImage) {
  SyntheticSceneOptions o;
  o.rings = 2;
  o.cameras_per_ring = 24;
  o.num_points = 1500;
  o.num_floor_points = 500;
  o.position_noise = 0;
  o.rotation_noise_deg = 0;
  SyntheticScene scene = MakeSyntheticScene(o);
  Reconstruction& rec = scene.reconstruction;
  UndistortKeypoints(rec);
  TriangulatePoints(TriangulationOptions(), rec);
  std::vector<int> all(rec.images.size(), 0), kept(rec.images.size(), 0);
  const std::vector<char> use = SelectAdjustedPoints(rec, 100);
  const std::vector<char> every = SelectAdjustedPoints(rec, 0);
  int used = 0, triangulated = 0;
  for (std::size_t p = 0; p < rec.points.size(); ++p) {
    EXPECT_EQ(every[p], rec.points[p].triangulated ? 1 : 0);
    if (!rec.points[p].triangulated) {
      EXPECT_EQ(use[p], 0);
      continue;
    }
    ++triangulated;
    used += use[p];
    for (const TrackElement& e : rec.points[p].inliers) {
      ++all[e.image];
      kept[e.image] += use[p];
    }
  }
  std::printf("%d of %d points adjusted\n", used, triangulated);
  EXPECT_LT(used, triangulated);
  for (std::size_t i = 0; i < rec.images.size(); ++i) EXPECT_GE(kept[i], std::min(100, all[i])) << i;
}

TEST(PoseRefinement, FramesMovedBeyondTheToleranceStayAtTheirPrior) {
  // A tolerance of one sigma (5 cm / 1 degree): the frames whose prior is further off than that
  // would move beyond it, so they are reverted and reported; the others are refined.
  SyntheticSceneOptions o;
  o.rings = 2;
  o.cameras_per_ring = 24;
  o.num_points = 400;
  o.num_floor_points = 400;
  SyntheticScene scene = MakeSyntheticScene(o);
  Reconstruction& rec = scene.reconstruction;
  PoseRefinementOptions options;
  options.tolerance_sigmas = 1.0;
  const PoseRefinementResult result = RefinePoses(options, rec);
  const double max_move = 0.05, max_turn = 1.0;
  int reverted = 0;
  for (const RefineImage& im : rec.images) {
    const double move = (im.cam_from_world.Inverse().translation - im.prior_cam_from_world.Inverse().translation).norm();
    const double turn = RotationAngleDeg(im.cam_from_world.rotation, im.prior_cam_from_world.rotation);
    EXPECT_LE(move, max_move + 1e-9) << im.frame_id;
    EXPECT_LE(turn, max_turn + 1e-9) << im.frame_id;
    if (im.refined) continue;
    ++reverted;
    EXPECT_LT(move, 1e-12);
    EXPECT_LT(turn, 1e-6);  // acos near 1
    EXPECT_NE(im.unrefined_reason.find("beyond the tolerance"), std::string::npos) << im.unrefined_reason;
  }
  std::printf("%d of %zu frames reverted to their prior\n", reverted, rec.images.size());
  EXPECT_EQ(result.unrefined, reverted);
  EXPECT_GT(reverted, 0);
  EXPECT_GT(result.refined, static_cast<int>(rec.images.size()) / 3);
}

TEST(PoseRefinement, NoTracksLeavesEveryFrameAtItsPriorWithAReason) {
  SyntheticSceneOptions o;
  o.rings = 1;
  o.cameras_per_ring = 6;
  o.num_points = 50;
  o.num_floor_points = 0;
  SyntheticScene scene = MakeSyntheticScene(o);
  Reconstruction& rec = scene.reconstruction;
  rec.points.clear();
  const PoseRefinementResult result = RefinePoses(PoseRefinementOptions(), rec);
  EXPECT_EQ(result.refined, 0);
  EXPECT_EQ(result.unrefined, 6);
  for (const RefineImage& im : rec.images) {
    EXPECT_FALSE(im.refined);
    EXPECT_FALSE(im.unrefined_reason.empty());
    EXPECT_EQ((im.cam_from_world.translation - im.prior_cam_from_world.translation).norm(), 0.0);
  }
}

}  // namespace
}  // namespace mavis
