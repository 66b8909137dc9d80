// Hand-written: PCL's GICP re-estimates covariances and a kd-tree per call and solves for the pose
// alone; the filter needs the residuals' normal equations at each iterate, which a voxel hash
// of precomputed planes gives in O(1) per point.
#include "flight/localization/plane_map.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Eigenvalues>

#include "core/error.h"
#include "core/parallel.h"
#include "core/voxel.h"

namespace mavis {
namespace {

struct VoxelSum {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  Eigen::Matrix3d outer = Eigen::Matrix3d::Zero();
  int n = 0;
};

}  // namespace

void PlaneMapOptions::Check() const {
  MAVIS_CHECK_INPUT(voxel > 0.01 && voxel <= 10, "plane map options: voxel must be in (0.01, 10] m, got {}", voxel);
  MAVIS_CHECK_INPUT(min_points >= 3, "plane map options: min_points must be >= 3, got {}", min_points);
  MAVIS_CHECK_INPUT(max_planarity > 0 && max_planarity <= 1, "plane map options: max_planarity must be in (0, 1], got {}",
                    max_planarity);
  MAVIS_CHECK_INPUT(min_residual > 0 && max_residual >= min_residual,
                    "plane map options: need 0 < min_residual <= max_residual, got {} and {} m", min_residual, max_residual);
}

std::uint64_t PlaneMap::Key(const Eigen::Vector3d& p) const {
  const Eigen::Vector3d c = (p / options_.voxel).array().floor();
  return VoxelKey(static_cast<std::int64_t>(c.x()), static_cast<std::int64_t>(c.y()), static_cast<std::int64_t>(c.z()));
}

PlaneMap::PlaneMap(const std::vector<Eigen::Vector3f>& points_in_world, const PlaneMapOptions& options)
    : options_(options), num_points_(points_in_world.size()) {
  options_.Check();
  MAVIS_CHECK_INPUT(!points_in_world.empty(), "plane map: the prior map has no points");
  // Points relative to their voxel's corner keep the sums well conditioned far from the origin.
  std::unordered_map<std::uint64_t, VoxelSum> sums;
  sums.reserve(points_in_world.size() / 16 + 16);
  for (const Eigen::Vector3f& pf : points_in_world) {
    const Eigen::Vector3d p = pf.cast<double>();
    if (!p.allFinite()) continue;
    VoxelSum& s = sums[Key(p)];
    const Eigen::Vector3d local = p - (p / options_.voxel).array().floor().matrix() * options_.voxel;
    s.sum += local;
    s.outer += local * local.transpose();
    ++s.n;
  }
  std::vector<std::pair<std::uint64_t, const VoxelSum*>> voxels;
  voxels.reserve(sums.size());
  for (const auto& [key, s] : sums) voxels.emplace_back(key, &s);
  std::sort(voxels.begin(), voxels.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  index_.reserve(voxels.size());
  for (const auto& [key, s] : voxels) {
    if (s->n < options_.min_points) continue;
    const Eigen::Vector3d mean_local = s->sum / s->n;
    const Eigen::Matrix3d cov = s->outer / s->n - mean_local * mean_local.transpose();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
    eig.computeDirect(cov);
    const Eigen::Vector3d lambda = eig.eigenvalues();  // ascending
    if (!(lambda(1) > 0) || lambda(0) > options_.max_planarity * lambda(1)) continue;
    const Eigen::Vector3d corner = VoxelIndexOfKey(key).cast<double>();
    index_.emplace(key, static_cast<std::uint32_t>(means_.size()));
    means_.push_back(corner * options_.voxel + mean_local);
    normals_.push_back(eig.eigenvectors().col(0).normalized());
  }
  MAVIS_CHECK_INPUT(!means_.empty(), "plane map: none of the {} map points form a plane at voxel {} m",
                    points_in_world.size(), options_.voxel);
}

MeasurementSystem PlaneMap::Linearize(const std::vector<Eigen::Vector3d>& points_in_body,
                                      const Rigid3d& world_from_body, double gate) const {
  constexpr std::size_t kChunk = 256;
  const std::size_t num_chunks = (points_in_body.size() + kChunk - 1) / kChunk;
  std::vector<MeasurementSystem> partial(num_chunks);
  const Eigen::Matrix3d r = world_from_body.rotation.toRotationMatrix();
  const double v = options_.voxel;
  const double max_dist2 = v * v;
  const Eigen::Vector3d offsets[7] = {{0, 0, 0}, {v, 0, 0}, {-v, 0, 0}, {0, v, 0}, {0, -v, 0}, {0, 0, v}, {0, 0, -v}};
  ParallelFor(num_chunks, [&](std::size_t begin, std::size_t end) {
    for (std::size_t c = begin; c < end; ++c) {
      MeasurementSystem& sys = partial[c];
      const std::size_t stop = std::min(points_in_body.size(), (c + 1) * kChunk);
      for (std::size_t i = c * kChunk; i < stop; ++i) {
        const Eigen::Vector3d& pb = points_in_body[i];
        const Eigen::Vector3d pw = r * pb + world_from_body.translation;
        int best = -1;
        double best_dist2 = max_dist2;
        for (const Eigen::Vector3d& o : offsets) {
          const auto it = index_.find(Key(pw + o));
          if (it == index_.end()) continue;
          const double d2 = (pw - means_[it->second]).squaredNorm();
          if (d2 < best_dist2) best_dist2 = d2, best = static_cast<int>(it->second);
        }
        if (best < 0) continue;
        const Eigen::Vector3d& n = normals_[best];
        const double res = n.dot(pw - means_[best]);
        if (std::abs(res) > gate) continue;
        Vector6d j;
        j.head<3>() = pb.cross(r.transpose() * n);  // ∂r/∂δθ for R·Exp(δθ)
        j.tail<3>() = n;
        sys.hessian.selfadjointView<Eigen::Upper>().rankUpdate(j);
        sys.gradient += j * res;
        sys.cost += res * res;
        ++sys.count;
      }
    }
  });
  MeasurementSystem total;
  for (const MeasurementSystem& part : partial) total += part;
  const Matrix6d full = total.hessian.selfadjointView<Eigen::Upper>();
  total.hessian = full;
  return total;
}

}  // namespace mavis
