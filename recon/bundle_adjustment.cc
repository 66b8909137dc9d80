#include "recon/bundle_adjustment.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>

#include <Eigen/Geometry>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/log.h"
#include "core/parallel.h"
#include "recon/cost_functions.h"

namespace mavis {

void BundleAdjustmentOptions::Check() const {
  MAVIS_CHECK_INPUT(loss == "huber" || loss == "cauchy" || loss == "none",
                    "bundle_adjustment.loss: '{}' is not one of huber, cauchy, none", loss);
  MAVIS_CHECK_INPUT(loss_scale > 0, "bundle_adjustment.loss_scale: {} must be positive", loss_scale);
  MAVIS_CHECK_INPUT(prior_position_sigma > 0, "bundle_adjustment.prior_position_sigma: {} must be positive",
                    prior_position_sigma);
  MAVIS_CHECK_INPUT(prior_rotation_sigma_deg > 0, "bundle_adjustment.prior_rotation_sigma_deg: {} must be positive",
                    prior_rotation_sigma_deg);
  MAVIS_CHECK_INPUT(linear_solver == "auto" || linear_solver == "sparse_schur" ||
                        linear_solver == "sparse_normal_cholesky" || linear_solver == "iterative_schur",
                    "bundle_adjustment.linear_solver: '{}' is not auto, sparse_schur, sparse_normal_cholesky or "
                    "iterative_schur",
                    linear_solver);
  MAVIS_CHECK_INPUT(preconditioner == "schur_jacobi" || preconditioner == "cluster_jacobi",
                    "bundle_adjustment.preconditioner: '{}' is not schur_jacobi or cluster_jacobi", preconditioner);
  MAVIS_CHECK_INPUT(pose_tolerance >= 0 && pose_tolerance < 1, "bundle_adjustment.pose_tolerance: {} is not in [0, 1)",
                    pose_tolerance);
  MAVIS_CHECK_INPUT(auto_iterative_images > 0, "bundle_adjustment.auto_iterative_images: {} must be positive",
                    auto_iterative_images);
  MAVIS_CHECK_INPUT(num_threads >= 0, "bundle_adjustment.num_threads: {} must not be negative", num_threads);
  MAVIS_CHECK_INPUT(max_iterations > 0, "bundle_adjustment.max_iterations: {} must be positive", max_iterations);
  MAVIS_CHECK_INPUT(function_tolerance > 0, "bundle_adjustment.function_tolerance: {} must be positive",
                    function_tolerance);
}

nlohmann::json BundleAdjustmentSummary::ToJson() const {
  return {{"usable", usable},         {"iterations", iterations}, {"images", images},
          {"points", points},         {"residuals", residuals},   {"initial_cost", initial_cost},
          {"final_cost", final_cost}, {"seconds", seconds},     {"solver", solver},
          {"linear_iterations", linear_iterations}, {"termination", termination}};
}

std::string ChooseLinearSolver(const BundleAdjustmentOptions& o, int images) {
  if (o.linear_solver != "auto") return o.linear_solver;
  return images > o.auto_iterative_images ? "iterative_schur" : "sparse_schur";
}

namespace {

// One progress line per adjustment: iterations done (of the cap), cost, and how far the poses
// moved in the last step; stops the solver once no pose moves by more than the tolerance.
class ProgressCallback : public ceres::IterationCallback {
 public:
  ProgressCallback(Progress& progress, const std::vector<std::array<double, 7>>& pose, std::vector<int> active,
                   double max_move, double max_turn_deg)
      : progress_(progress), pose_(pose), active_(std::move(active)), max_move_(max_move),
        max_turn_deg_(max_turn_deg), last_(pose) {}

  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    if (s.iteration == 0) {
      initial_cost_ = s.cost;
      return ceres::SOLVER_CONTINUE;
    }
    progress_.Add();
    if (!s.step_is_successful) return ceres::SOLVER_CONTINUE;
    // Largest change of a camera centre and of a rotation over this step.
    double move = 0.0, turn = 0.0;
    for (int i : active_) {
      const auto& a = pose_[i];
      const auto& b = last_[i];
      const Eigen::Quaterniond qa(a[0], a[1], a[2], a[3]), qb(b[0], b[1], b[2], b[3]);
      const Eigen::Vector3d ca = -(qa.conjugate() * Eigen::Vector3d(a[4], a[5], a[6]));
      const Eigen::Vector3d cb = -(qb.conjugate() * Eigen::Vector3d(b[4], b[5], b[6]));
      move = std::max(move, (ca - cb).norm());
      turn = std::max(turn, qa.angularDistance(qb) * 180.0 / M_PI);
      last_[i] = a;
    }
    progress_.SetStatus(fmt::format("cost {:.6g} ({:.3g} of the start), largest pose step {:.2g} mm {:.2g} deg",
                                    s.cost, initial_cost_ > 0 ? s.cost / initial_cost_ : 1.0, 1e3 * move, turn));
    spdlog::debug("bundle adjustment iteration {}: cost {:.8g}, largest pose step {:.3g} mm / {:.3g} deg, {} CG "
                  "steps, {:.2f} s",
                  s.iteration, s.cost, 1e3 * move, turn, s.linear_solver_iterations, s.cumulative_time_in_seconds);
    if (move <= max_move_ && turn <= max_turn_deg_) {
      poses_settled_ = true;
      return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    }
    return ceres::SOLVER_CONTINUE;
  }
  bool poses_settled() const { return poses_settled_; }

 private:
  Progress& progress_;
  const std::vector<std::array<double, 7>>& pose_;
  std::vector<int> active_;
  double max_move_, max_turn_deg_;
  std::vector<std::array<double, 7>> last_;
  double initial_cost_ = 0.0;
  bool poses_settled_ = false;
};

bool SingleFocal(CameraModel m) {
  return m == CameraModel::kSimplePinhole || m == CameraModel::kSimpleRadial || m == CameraModel::kRadial;
}

int NumDistortion(CameraModel m) {
  switch (m) {
    case CameraModel::kSimplePinhole:
    case CameraModel::kPinhole: return 0;
    case CameraModel::kSimpleRadial: return 1;
    case CameraModel::kRadial: return 2;
    case CameraModel::kOpenCV: return 4;
    case CameraModel::kFullOpenCV: return 8;
  }
  return 0;
}

std::array<double, 12> PackIntrinsics(const Camera& camera) {
  std::array<double, 12> p{camera.fx(), camera.fy(), camera.cx(), camera.cy()};
  const Distortion8 d = camera.distortion();
  std::copy(d.begin(), d.end(), p.begin() + 4);
  return p;
}

void UnpackIntrinsics(const std::array<double, 12>& p, Camera& camera) {
  const bool single = SingleFocal(camera.model);
  std::vector<double>& out = camera.params;
  if (single) {
    out[0] = p[0];
    out[1] = p[2];
    out[2] = p[3];
    for (int i = 0; i < NumDistortion(camera.model); ++i) out[3 + i] = p[4 + i];
  } else {
    for (int i = 0; i < 4; ++i) out[i] = p[i];
    for (int i = 0; i < NumDistortion(camera.model); ++i) out[4 + i] = p[4 + i];
  }
}

}  // namespace

BundleAdjustmentSummary BundleAdjust(const BundleAdjustmentOptions& o, Reconstruction& rec,
                                     const std::vector<char>* use_points) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  const int n_images = static_cast<int>(rec.images.size());
  // Ceres' quaternions are w x y z; Eigen stores x y z w.
  std::vector<std::array<double, 7>> pose(n_images);
  for (int i = 0; i < n_images; ++i) {
    const Rigid3d& p = rec.images[i].cam_from_world;
    pose[i] = {p.rotation.w(), p.rotation.x(), p.rotation.y(), p.rotation.z(),
               p.translation.x(), p.translation.y(), p.translation.z()};
  }
  std::array<double, 12> intrinsics = PackIntrinsics(rec.camera);
  const bool single = SingleFocal(rec.camera.model);
  const bool refine_camera = o.refine_focal || o.refine_principal_point || o.refine_distortion;

  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  // The loss is shared by every residual; the problem must not delete it.
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  ceres::ProductManifold<ceres::QuaternionManifold, ceres::EuclideanManifold<3>> pose_manifold;
  std::unique_ptr<ceres::LossFunction> loss;
  if (o.loss == "huber") loss = std::make_unique<ceres::HuberLoss>(o.loss_scale);
  if (o.loss == "cauchy") loss = std::make_unique<ceres::CauchyLoss>(o.loss_scale);

  std::vector<int> observations(n_images, 0);
  BundleAdjustmentSummary summary;
  std::vector<char> adjusted(rec.points.size(), 0);
  for (std::size_t p = 0; p < rec.points.size(); ++p) {
    Point3D& point = rec.points[p];
    if (!point.triangulated || (use_points && !(*use_points)[p])) continue;
    adjusted[p] = 1;
    ++summary.points;
    for (const TrackElement& e : point.inliers) {
      if (rec.images[e.image].excluded) continue;
      const Eigen::Vector2d& kp = rec.images[e.image].keypoints[e.keypoint];
      if (refine_camera) {
        problem.AddResidualBlock(ReprojectionCost::Create(kp.x(), kp.y(), single), loss.get(), pose[e.image].data(),
                                 point.xyz.data(), intrinsics.data());
      } else {
        problem.AddResidualBlock(FixedCameraReprojectionCost::Create(kp.x(), kp.y(), intrinsics.data(), single),
                                 loss.get(), pose[e.image].data(), point.xyz.data());
      }
      ++observations[e.image];
      ++summary.residuals;
    }
  }
  if (summary.residuals == 0) {
    summary.report = "no observations to adjust";
    return summary;
  }
  const double rotation_sigma = o.prior_rotation_sigma_deg * M_PI / 180.0 / std::sqrt(3.0);
  const double position_sigma = o.prior_position_sigma / std::sqrt(3.0);
  for (int i = 0; i < n_images; ++i) {
    if (observations[i] == 0) continue;
    ++summary.images;
    const Rigid3d& prior = rec.images[i].prior_cam_from_world;
    const double prior_q[4] = {prior.rotation.w(), prior.rotation.x(), prior.rotation.y(), prior.rotation.z()};
    const Eigen::Vector3d centre = prior.Inverse().translation;
    problem.AddResidualBlock(PosePriorCost::Create(prior_q, centre.data(), rotation_sigma, position_sigma), nullptr,
                             pose[i].data());
    problem.SetManifold(pose[i].data(), &pose_manifold);
  }

  // Intrinsics the options keep fixed (and those the model does not have) stay constant.
  std::unique_ptr<ceres::SubsetManifold> intrinsics_manifold;
  if (refine_camera) {
    std::vector<int> fixed;
    for (int i = 0; i < 12; ++i) {
      const bool keep = i < 2    ? o.refine_focal && !(single && i == 1)
                        : i < 4 ? o.refine_principal_point
                                : o.refine_distortion && i - 4 < NumDistortion(rec.camera.model);
      if (!keep) fixed.push_back(i);
    }
    if (fixed.size() == 12) {
      problem.SetParameterBlockConstant(intrinsics.data());
    } else if (!fixed.empty()) {
      intrinsics_manifold = std::make_unique<ceres::SubsetManifold>(12, fixed);
      problem.SetManifold(intrinsics.data(), intrinsics_manifold.get());
    }
  }

  // Sparse Schur factors the reduced camera system: its fill grows with the camera pairs that
  // share points, and building it costs Σ (track length)² per iteration, so with dense frames
  // (long tracks) it dominates. Iterative Schur runs conjugate gradients on the implicit
  // complement (cost linear in the observations), preconditioned by its block diagonal.
  summary.solver = ChooseLinearSolver(o, summary.images);
  ceres::Solver::Options solver;
  solver.linear_solver_type = summary.solver == "sparse_schur"      ? ceres::SPARSE_SCHUR
                              : summary.solver == "iterative_schur" ? ceres::ITERATIVE_SCHUR
                                                                    : ceres::SPARSE_NORMAL_CHOLESKY;
  solver.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
  if (summary.solver == "iterative_schur") {
    solver.preconditioner_type = o.preconditioner == "cluster_jacobi" ? ceres::CLUSTER_JACOBI : ceres::SCHUR_JACOBI;
    summary.solver += "/" + o.preconditioner;
  }
  if (summary.solver != "sparse_normal_cholesky") {
    // Points first: the Schur complement eliminates them, leaving the small camera system.
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (std::size_t p = 0; p < rec.points.size(); ++p) {
      if (adjusted[p] && problem.HasParameterBlock(rec.points[p].xyz.data()))
        ordering->AddElementToGroup(rec.points[p].xyz.data(), 0);
    }
    for (int i = 0; i < n_images; ++i) {
      if (observations[i] == 0) continue;
      ordering->AddElementToGroup(pose[i].data(), 1);
    }
    if (refine_camera) ordering->AddElementToGroup(intrinsics.data(), 1);
    solver.linear_solver_ordering = ordering;
  }
  solver.max_num_iterations = o.max_iterations;
  solver.function_tolerance = o.function_tolerance;
  solver.num_threads = o.num_threads > 0 ? o.num_threads : NumThreads();
  solver.minimizer_progress_to_stdout = false;
  solver.logging_type = ceres::SILENT;
  Progress progress(fmt::format("bundle adjustment ({} images, {} points, {} observations, {})", summary.images,
                                summary.points, summary.residuals, summary.solver),
                    o.max_iterations);
  std::vector<int> active;
  for (int i = 0; i < n_images; ++i)
    if (observations[i] > 0) active.push_back(i);
  // With the camera refined too, settled poses do not mean settled intrinsics: Ceres' tolerances decide.
  const double tolerance = refine_camera ? -1.0 : o.pose_tolerance;
  ProgressCallback callback(progress, pose, std::move(active), tolerance * o.prior_position_sigma,
                            tolerance * o.prior_rotation_sigma_deg);
  solver.callbacks.push_back(&callback);
  solver.update_state_every_iteration = true;
  ceres::Solver::Summary ceres_summary;
  ceres::Solve(solver, &problem, &ceres_summary);
  progress.Finish();
  spdlog::debug("bundle adjustment: {}", ceres_summary.BriefReport());
  spdlog::debug("{}", ceres_summary.FullReport());

  summary.usable = ceres_summary.IsSolutionUsable();
  summary.iterations = static_cast<int>(ceres_summary.iterations.size());
  summary.initial_cost = ceres_summary.initial_cost;
  summary.final_cost = ceres_summary.final_cost;
  summary.report = ceres_summary.BriefReport();
  for (const ceres::IterationSummary& it : ceres_summary.iterations) summary.linear_iterations += it.linear_solver_iterations;
  summary.termination = ceres_summary.termination_type == ceres::CONVERGENCE      ? "convergence"
                        : ceres_summary.termination_type == ceres::NO_CONVERGENCE ? "no_convergence"
                        : ceres_summary.termination_type == ceres::USER_SUCCESS   ? "poses_settled"
                                                                                  : "failure";
  if (summary.usable) {
    for (int i = 0; i < n_images; ++i) {
      if (observations[i] == 0) continue;
      const auto& p = pose[i];
      rec.images[i].cam_from_world =
          Rigid3d(Eigen::Quaterniond(p[0], p[1], p[2], p[3]), Eigen::Vector3d(p[4], p[5], p[6]));
    }
    if (refine_camera) {
      UnpackIntrinsics(intrinsics, rec.camera);
      UndistortKeypoints(rec);
    }
  }
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

nlohmann::json ReprojectionStats::ToJson() const {
  return {{"observations", observations}, {"mean_px", mean}, {"median_px", median}, {"p95_px", p95}, {"max_px", max}};
}

ReprojectionStats ComputeReprojectionStats(const Reconstruction& rec) {
  ReprojectionStats stats;
  const std::size_t n = rec.images.size();
  std::vector<double> sum(n, 0.0), all;
  stats.per_image_count.assign(n, 0);
  for (const Point3D& point : rec.points) {
    if (!point.triangulated) continue;
    for (const TrackElement& e : point.inliers) {
      if (rec.images[e.image].excluded) continue;
      const double err = ReprojectionError(rec, e.image, e.keypoint, point.xyz);
      all.push_back(err);
      sum[e.image] += err;
      ++stats.per_image_count[e.image];
    }
  }
  stats.per_image_mean.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    stats.per_image_mean[i] = stats.per_image_count[i] > 0 ? sum[i] / stats.per_image_count[i]
                                                           : std::numeric_limits<double>::quiet_NaN();
  }
  stats.observations = static_cast<int>(all.size());
  if (all.empty()) return stats;
  double total = 0.0;
  for (double e : all) total += e;
  stats.mean = total / all.size();
  std::sort(all.begin(), all.end());
  stats.median = all[all.size() / 2];
  stats.p95 = all[std::min(all.size() - 1, static_cast<std::size_t>(0.95 * all.size()))];
  stats.max = all.back();
  stats.errors = std::move(all);
  return stats;
}

int FilterObservations(Reconstruction& rec, double max_error) {
  int dropped = 0;
  for (Point3D& point : rec.points) {
    if (!point.triangulated) continue;
    std::vector<TrackElement> kept;
    double sum = 0.0;
    for (const TrackElement& e : point.inliers) {
      const double err = ReprojectionError(rec, e.image, e.keypoint, point.xyz);
      if (err <= max_error) {
        kept.push_back(e);
        sum += err;
      } else {
        ++dropped;
      }
    }
    point.inliers = std::move(kept);
    point.error = point.inliers.empty() ? 0.0 : sum / point.inliers.size();
    if (point.inliers.size() < 2) {
      dropped += static_cast<int>(point.inliers.size());
      point.inliers.clear();
      point.triangulated = false;
    }
  }
  return dropped;
}

}  // namespace mavis
