#include "recon/triangulation.h"

#include <algorithm>
#include <atomic>
#include <cmath>

#include <Eigen/Dense>

#include "core/error.h"
#include "core/parallel.h"

namespace mavis {

void TriangulationOptions::Check() const {
  MAVIS_CHECK_INPUT(min_angle_deg >= 0 && min_angle_deg < 90, "triangulation.min_angle_deg: {} is not in [0, 90)",
                    min_angle_deg);
  MAVIS_CHECK_INPUT(max_reprojection_error > 0, "triangulation.max_reprojection_error: {} must be positive",
                    max_reprojection_error);
  MAVIS_CHECK_INPUT(min_track_length >= 2, "triangulation.min_track_length: {} must be at least 2", min_track_length);
  MAVIS_CHECK_INPUT(refine_iterations >= 0, "triangulation.refine_iterations: {} must not be negative",
                    refine_iterations);
}

std::optional<Eigen::Vector3d> TriangulateDlt(const std::vector<Rigid3d>& cam_from_world,
                                              const std::vector<Eigen::Vector2d>& rays) {
  const int n = static_cast<int>(rays.size());
  if (n < 2 || cam_from_world.size() != rays.size()) return std::nullopt;
  // Accumulating AᵀA (4x4) instead of A keeps the cost independent of the track length.
  Eigen::Matrix4d ata = Eigen::Matrix4d::Zero();
  for (int i = 0; i < n; ++i) {
    const Eigen::Matrix<double, 3, 4> p = cam_from_world[i].ToMatrix().topRows<3>();
    const Eigen::RowVector4d r0 = rays[i].x() * p.row(2) - p.row(0);
    const Eigen::RowVector4d r1 = rays[i].y() * p.row(2) - p.row(1);
    ata += r0.transpose() * r0 + r1.transpose() * r1;
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> eig(ata);
  const Eigen::Vector4d h = eig.eigenvectors().col(0);
  if (std::abs(h[3]) < 1e-12 || !h.allFinite()) return std::nullopt;
  return Eigen::Vector3d(h.head<3>() / h[3]);
}

Eigen::Vector3d RefinePoint(const std::vector<Rigid3d>& cam_from_world, const std::vector<Eigen::Vector2d>& rays,
                            const Eigen::Vector3d& x0, int iterations) {
  Eigen::Vector3d x = x0;
  for (int it = 0; it < iterations; ++it) {
    Eigen::Matrix3d jtj = Eigen::Matrix3d::Zero();
    Eigen::Vector3d jtr = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < rays.size(); ++i) {
      const Eigen::Matrix3d r = cam_from_world[i].rotation.toRotationMatrix();
      const Eigen::Vector3d p = r * x + cam_from_world[i].translation;
      if (p.z() <= 1e-9) continue;
      const double iz = 1.0 / p.z();
      const Eigen::Vector2d res(p.x() * iz - rays[i].x(), p.y() * iz - rays[i].y());
      Eigen::Matrix<double, 2, 3> dp;
      dp << iz, 0, -p.x() * iz * iz, 0, iz, -p.y() * iz * iz;
      const Eigen::Matrix<double, 2, 3> j = dp * r;
      jtj += j.transpose() * j;
      jtr += j.transpose() * res;
    }
    const Eigen::Vector3d step = jtj.ldlt().solve(-jtr);
    if (!step.allFinite()) break;
    x += step;
    if (step.norm() < 1e-10 * (1.0 + x.norm())) break;
  }
  return x;
}

namespace {
enum class Outcome { kOk, kTooFew, kAngle, kError };

Outcome Triangulate(const TriangulationOptions& o, const Reconstruction& rec, Point3D& point) {
  std::vector<TrackElement> obs;
  for (const TrackElement& e : point.track) {
    if (!rec.images[e.image].excluded) obs.push_back(e);
  }
  point.triangulated = false;
  point.inliers.clear();
  while (static_cast<int>(obs.size()) >= o.min_track_length) {
    std::vector<Rigid3d> poses;
    std::vector<Eigen::Vector2d> rays;
    for (const TrackElement& e : obs) {
      poses.push_back(rec.images[e.image].cam_from_world);
      rays.push_back(rec.images[e.image].rays[e.keypoint]);
    }
    const std::optional<Eigen::Vector3d> dlt = TriangulateDlt(poses, rays);
    if (!dlt) return Outcome::kAngle;
    const Eigen::Vector3d x = RefinePoint(poses, rays, *dlt, o.refine_iterations);
    std::size_t worst = 0;
    double worst_error = -1.0, sum = 0.0;
    for (std::size_t i = 0; i < obs.size(); ++i) {
      const double err = ReprojectionError(rec, obs[i].image, obs[i].keypoint, x);
      sum += err;
      if (err > worst_error) {
        worst_error = err;
        worst = i;
      }
    }
    if (worst_error > o.max_reprojection_error) {
      obs.erase(obs.begin() + static_cast<std::ptrdiff_t>(worst));
      continue;
    }
    double max_angle = 0.0;
    for (std::size_t i = 0; i < obs.size(); ++i) {
      const Eigen::Vector3d a = (x - rec.Centre(obs[i].image)).normalized();
      for (std::size_t j = i + 1; j < obs.size(); ++j) {
        const Eigen::Vector3d b = (x - rec.Centre(obs[j].image)).normalized();
        max_angle = std::max(max_angle, std::acos(std::clamp(a.dot(b), -1.0, 1.0)));
      }
    }
    if (max_angle * 180.0 / M_PI < o.min_angle_deg) return Outcome::kAngle;
    point.xyz = x;
    point.inliers = std::move(obs);
    point.error = sum / static_cast<double>(point.inliers.size());
    point.triangulated = true;
    return Outcome::kOk;
  }
  return point.track.size() >= 2 && obs.size() < point.track.size() ? Outcome::kError : Outcome::kTooFew;
}
}  // namespace

bool TriangulateTrack(const TriangulationOptions& options, const Reconstruction& rec, Point3D& point) {
  return Triangulate(options, rec, point) == Outcome::kOk;
}

nlohmann::json TriangulationStats::ToJson() const {
  return {{"attempted", attempted}, {"triangulated", triangulated}, {"too_few_views", too_few_views},
          {"small_angle", small_angle}, {"large_error", large_error}};
}

TriangulationStats TriangulatePoints(const TriangulationOptions& options, Reconstruction& rec) {
  options.Check();
  std::atomic<int> ok{0}, few{0}, angle{0}, error{0};
  ParallelFor(rec.points.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t p = begin; p < end; ++p) {
      switch (Triangulate(options, rec, rec.points[p])) {
        case Outcome::kOk: ++ok; break;
        case Outcome::kTooFew: ++few; break;
        case Outcome::kAngle: ++angle; break;
        case Outcome::kError: ++error; break;
      }
    }
  }, 64);
  TriangulationStats stats;
  stats.attempted = static_cast<int>(rec.points.size());
  stats.triangulated = ok;
  stats.too_few_views = few;
  stats.small_angle = angle;
  stats.large_error = error;
  return stats;
}

}  // namespace mavis
