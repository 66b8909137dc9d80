#include "flight/localization/vgicp.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "core/error.h"
#include "core/parallel.h"

namespace mavis {
namespace {

constexpr std::size_t kChunk = 256;     // points per partial sum: the reduction is fixed, whatever the threads
constexpr std::size_t kCellChunk = 64;  // neighbour-search cells per task

// fn(c) for every chunk c of `chunk` items of [0, n): serially, on the process budget, or on at most
// `threads` groups of consecutive chunks. Each chunk writes only its own output, so the result is
// the same in every case.
template <typename F>
void ForEachChunk(std::size_t n, std::size_t chunk, int threads, F&& fn) {
  const std::size_t chunks = (n + chunk - 1) / chunk;
  if (threads == 1) {
    for (std::size_t c = 0; c < chunks; ++c) fn(c);
    return;
  }
  const std::size_t groups = threads == 0 ? chunks : std::min<std::size_t>(chunks, threads);
  ParallelFor(groups, [&](std::size_t begin, std::size_t end) {
    for (std::size_t g = begin; g < end; ++g) {
      for (std::size_t c = g * chunks / groups; c < (g + 1) * chunks / groups; ++c) fn(c);
    }
  });
}

const Eigen::Vector3i kFaceOffsets[6] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};

Eigen::Vector3i IndexOf(const Eigen::Vector3d& p, double inv_size) {
  return (p * inv_size).array().floor().cast<int>();
}

// Scan points with their covariance from the k nearest neighbours (a voxel grid of the search
// radius, the 27 cells around the point); `usable` is 0 where fewer than 4 neighbours were found.
struct Source {
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Matrix3d> covariances;
  std::vector<std::uint8_t> usable;
};

Source PrepareSource(const std::vector<Eigen::Vector3f>& points_in, const VgicpOptions& o) {
  Source s;
  s.points.reserve(points_in.size());
  for (const Eigen::Vector3f& p : points_in) {
    if (p.allFinite()) s.points.push_back(p.cast<double>());
  }
  const std::size_t n = s.points.size();
  s.covariances.assign(n, Eigen::Matrix3d::Zero());
  s.usable.assign(n, 1);
  if (o.metric == VgicpMetric::kPointToPlane) return s;  // Ω does not use them

  const double inv_cell = 1.0 / o.neighbor_radius;
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed(n);
  for (std::size_t i = 0; i < n; ++i) keyed[i] = {VoxelKey(IndexOf(s.points[i], inv_cell)), static_cast<std::uint32_t>(i)};
  std::sort(keyed.begin(), keyed.end());
  std::vector<Eigen::Vector3i> cells;
  std::vector<std::uint32_t> start;  // cell c holds keyed[start[c], start[c + 1])
  for (std::size_t i = 0; i < n; ++i) {
    if (i == 0 || keyed[i].first != keyed[i - 1].first) {
      cells.push_back(VoxelIndexOfKey(keyed[i].first));
      start.push_back(static_cast<std::uint32_t>(i));
    }
  }
  start.push_back(static_cast<std::uint32_t>(n));
  const VoxelTable table(cells);
  std::vector<double> xs(n), ys(n), zs(n);  // the points in cell order, structure of arrays: the scans below are linear
  for (std::size_t j = 0; j < n; ++j) {
    const Eigen::Vector3d& q = s.points[keyed[j].second];
    xs[j] = q.x(), ys[j] = q.y(), zs[j] = q.z();
  }
  const float radius2 = static_cast<float>(o.neighbor_radius * o.neighbor_radius);
  const std::size_t k = static_cast<std::size_t>(o.num_neighbors);
  // Per cell: the candidates of its 27 neighbour cells gathered once, then every point of the cell.
  ForEachChunk(cells.size(), kCellChunk, o.num_threads, [&](std::size_t c) {
    std::vector<float> cx, cy, cz, dist2;  // candidates relative to the cell's corner, in float (centimetre scale)
    std::vector<std::pair<float, std::uint32_t>> near;
    for (std::size_t cell = c * kCellChunk; cell < std::min(cells.size(), (c + 1) * kCellChunk); ++cell) {
      cx.clear(), cy.clear(), cz.clear();
      const Eigen::Vector3d corner = cells[cell].cast<double>() * o.neighbor_radius;
      for (int dz = -1; dz <= 1; ++dz) {
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            const int id = table.Find(cells[cell] + Eigen::Vector3i(dx, dy, dz));
            if (id < 0) continue;
            for (std::uint32_t m = start[id]; m < start[id + 1]; ++m) {
              cx.push_back(static_cast<float>(xs[m] - corner.x()));
              cy.push_back(static_cast<float>(ys[m] - corner.y()));
              cz.push_back(static_cast<float>(zs[m] - corner.z()));
            }
          }
        }
      }
      dist2.resize(cx.size());
      for (std::uint32_t j = start[cell]; j < start[cell + 1]; ++j) {
        const std::uint32_t i = keyed[j].second;
        // Squared distances in one vectorisable pass, then the k nearest within the radius, kept
        // sorted by insertion (k is small).
        const float px = static_cast<float>(xs[j] - corner.x()), py = static_cast<float>(ys[j] - corner.y()),
                    pz = static_cast<float>(zs[j] - corner.z());
        for (std::size_t m = 0; m < cx.size(); ++m) {
          const float ex = cx[m] - px, ey = cy[m] - py, ez = cz[m] - pz;
          dist2[m] = ex * ex + ey * ey + ez * ez;
        }
        near.clear();
        for (std::uint32_t m = 0; m < cx.size(); ++m) {
          const float d2 = dist2[m];
          if (d2 > radius2 || (near.size() == k && d2 >= near.back().first)) continue;
          if (near.size() < k) near.emplace_back();
          std::size_t at = near.size() - 1;
          for (; at > 0 && near[at - 1].first > d2; --at) near[at] = near[at - 1];
          near[at] = {d2, m};
        }
        if (near.size() < 4) {
          s.usable[i] = 0;
          continue;
        }
        // Relative to the point: well conditioned far from the origin.
        Eigen::Vector3d mean = Eigen::Vector3d::Zero();
        for (const auto& [d2, m] : near) mean += Eigen::Vector3d(cx[m] - px, cy[m] - py, cz[m] - pz);
        mean /= static_cast<double>(near.size());
        Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
        for (const auto& [d2, m] : near) {
          const Eigen::Vector3d e = Eigen::Vector3d(cx[m] - px, cy[m] - py, cz[m] - pz) - mean;
          cov += e * e.transpose();
        }
        s.covariances[i] = cov / static_cast<double>(near.size());
      }
    }
  });
  return s;
}

// Σ over the matched points at T: JᵀΩJ, JᵀΩr, rᵀΩr and their count (one pair per point).
MeasurementSystem Linearize(const VgicpTargetMap& map, const Source& src, const Rigid3d& t) {
  const VgicpOptions& o = map.options();
  const std::size_t n = src.points.size();
  const double inv_voxel = 1.0 / o.voxel_size;
  const Eigen::Matrix3d r = t.rotation.toRotationMatrix();
  std::vector<MeasurementSystem> partial((n + kChunk - 1) / kChunk);
  ForEachChunk(n, kChunk, o.num_threads, [&](std::size_t c) {
    MeasurementSystem& sys = partial[c];
    Eigen::Matrix<double, 3, 6> j;
    for (std::size_t i = c * kChunk; i < std::min(n, (c + 1) * kChunk); ++i) {
      if (!src.usable[i]) continue;
      const Eigen::Vector3d& p = src.points[i];
      // The paper's correspondence: the nearest voxel mean among the searched voxels.
      const Eigen::Vector3d q = t * p;
      const Eigen::Vector3i base = IndexOf(q, inv_voxel);
      int v = map.Find(base);
      double best = v < 0 ? std::numeric_limits<double>::infinity() : (map.mean(v) - q).squaredNorm();
      const std::int32_t* neighbors = v < 0 ? nullptr : map.face_neighbors(v);  // precomputed: no lookups
      for (int k = 1; k < o.correspondence_voxels; ++k) {
        const int candidate = neighbors ? neighbors[k - 1] : map.Find(base + kFaceOffsets[k - 1]);
        if (candidate < 0) continue;
        const double d2 = (map.mean(candidate) - q).squaredNorm();
        if (d2 < best) best = d2, v = candidate;
      }
      if (v < 0) continue;
      const Eigen::Vector3d res = VgicpResidual(map.mean(v), t, p, &j);
      Eigen::Matrix3d omega;
      if (o.metric == VgicpMetric::kPointToPlane) {
        omega = map.normal(v) * map.normal(v).transpose();
      } else {
        const Eigen::Matrix3d rcr = r * src.covariances[i] * r.transpose();
        const Eigen::Matrix3d inv = (map.covariance(v) + rcr + o.lambda * Eigen::Matrix3d::Identity()).inverse();
        omega = (o.weight / inv.norm()) * inv;
      }
      const Eigen::Matrix<double, 6, 3> jt_omega = j.transpose() * omega;
      sys.hessian.noalias() += jt_omega * j;
      sys.gradient.noalias() += jt_omega * res;
      sys.cost += res.dot(omega * res);
      ++sys.count;
    }
  });
  MeasurementSystem total;
  for (const MeasurementSystem& part : partial) total += part;
  return total;
}

// T ⊕ δ = (R·Exp(δθ), t + δp): the ESKF's ⊕ on the pose part of its error state.
Rigid3d Plus(const Rigid3d& t, const Vector6d& delta) {
  NominalState x;
  x.world_from_body = t.rotation;
  x.position = t.translation;
  ErrorState dx = ErrorState::Zero();
  dx.segment<3>(kThetaIdx) = delta.head<3>();
  dx.segment<3>(kPosIdx) = delta.tail<3>();
  return Inject(x, dx).Pose();
}

}  // namespace

void VgicpOptions::Check() const {
  MAVIS_CHECK_INPUT(voxel_size > 0.01 && voxel_size <= 10, "vgicp options: voxel_size must be in (0.01, 10] m, got {}",
                    voxel_size);
  MAVIS_CHECK_INPUT(min_voxel_points >= 3, "vgicp options: min_voxel_points must be >= 3, got {}", min_voxel_points);
  MAVIS_CHECK_INPUT(lambda >= 0 && std::isfinite(lambda), "vgicp options: lambda must be >= 0 m², got {}", lambda);
  MAVIS_CHECK_INPUT(weight > 0 && std::isfinite(weight), "vgicp options: weight must be > 0, got {}", weight);
  MAVIS_CHECK_INPUT(num_neighbors >= 4 && num_neighbors <= 100, "vgicp options: num_neighbors must be in [4, 100], got {}",
                    num_neighbors);
  MAVIS_CHECK_INPUT(neighbor_radius > 0 && neighbor_radius <= 10,
                    "vgicp options: neighbor_radius must be in (0, 10] m, got {}", neighbor_radius);
  MAVIS_CHECK_INPUT(correspondence_voxels == 1 || correspondence_voxels == 7,
                    "vgicp options: correspondence_voxels must be 1 or 7, got {}", correspondence_voxels);
  MAVIS_CHECK_INPUT(metric != VgicpMetric::kDistribution || lambda > 0,
                    "vgicp options: lambda must be > 0 for the distribution metric, got {}", lambda);
  MAVIS_CHECK_INPUT(max_iterations >= 1, "vgicp options: max_iterations must be >= 1, got {}", max_iterations);
  MAVIS_CHECK_INPUT(translation_tolerance > 0, "vgicp options: translation_tolerance must be > 0 m, got {}",
                    translation_tolerance);
  MAVIS_CHECK_INPUT(rotation_tolerance_deg > 0, "vgicp options: rotation_tolerance_deg must be > 0, got {}",
                    rotation_tolerance_deg);
  MAVIS_CHECK_INPUT(num_threads >= 0, "vgicp options: num_threads must be >= 0, got {}", num_threads);
}

VgicpTargetMap::VgicpTargetMap(const std::vector<Eigen::Vector3f>& points_in_world, const VgicpOptions& options)
    : options_(options) {
  options_.Check();
  const double inv = 1.0 / options_.voxel_size;
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed;
  keyed.reserve(points_in_world.size());
  for (std::size_t i = 0; i < points_in_world.size(); ++i) {
    const Eigen::Vector3d p = points_in_world[i].cast<double>();
    if (p.allFinite()) keyed.emplace_back(VoxelKey(IndexOf(p, inv)), static_cast<std::uint32_t>(i));
  }
  std::sort(keyed.begin(), keyed.end());
  std::vector<std::pair<std::size_t, std::size_t>> runs;  // [begin, end) of each voxel with enough points
  for (std::size_t a = 0; a < keyed.size();) {
    std::size_t b = a;
    while (b < keyed.size() && keyed[b].first == keyed[a].first) ++b;
    if (static_cast<int>(b - a) >= options_.min_voxel_points) runs.emplace_back(a, b);
    a = b;
  }
  MAVIS_CHECK_INPUT(!runs.empty(), "vgicp target map: no voxel of {} m holds {} of the {} map points",
                    options_.voxel_size, options_.min_voxel_points, points_in_world.size());
  std::vector<Eigen::Vector3i> indices(runs.size());
  means_.resize(runs.size());
  normals_.resize(runs.size());
  covariances_.resize(runs.size());
  ParallelFor(runs.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t v = begin; v < end; ++v) {
      const auto [a, b] = runs[v];
      indices[v] = VoxelIndexOfKey(keyed[a].first);
      // Relative to the voxel's corner: well conditioned far from the origin.
      const Eigen::Vector3d corner = indices[v].cast<double>() * options_.voxel_size;
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      Eigen::Matrix3d outer = Eigen::Matrix3d::Zero();
      for (std::size_t k = a; k < b; ++k) {
        const Eigen::Vector3d local = points_in_world[keyed[k].second].cast<double>() - corner;
        sum += local;
        outer += local * local.transpose();
      }
      const double count = static_cast<double>(b - a);
      const Eigen::Vector3d mean = sum / count;
      covariances_[v] = outer / count - mean * mean.transpose();
      means_[v] = corner + mean;
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
      eig.computeDirect(covariances_[v]);
      normals_[v] = eig.eigenvectors().col(0).normalized();
    }
  }, 64);
  table_ = VoxelTable(indices);
  face_neighbors_.resize(6 * indices.size());
  for (std::size_t v = 0; v < indices.size(); ++v) {
    for (int k = 0; k < 6; ++k) face_neighbors_[6 * v + k] = table_.Find(indices[v] + kFaceOffsets[k]);
  }
}

Eigen::Vector3d VgicpResidual(const Eigen::Vector3d& mean, const Rigid3d& target_from_source,
                              const Eigen::Vector3d& point, Eigen::Matrix<double, 3, 6>* jacobian) {
  const Eigen::Vector3d rp = target_from_source.rotation * point;
  if (jacobian) {
    // ∂(R·Exp(δθ)p)/∂δθ = −R[p]× = −[Rp]×R.
    const Eigen::Matrix3d r = target_from_source.rotation.toRotationMatrix();
    Eigen::Matrix3d skew;
    skew << 0, -point.z(), point.y(), point.z(), 0, -point.x(), -point.y(), point.x(), 0;
    jacobian->leftCols<3>() = -r * skew;
    jacobian->rightCols<3>().setIdentity();
  }
  return rp + target_from_source.translation - mean;
}

VgicpResult Register(const VgicpTargetMap& target, const std::vector<Eigen::Vector3f>& source_points,
                     const Rigid3d& initial_guess) {
  const VgicpOptions& o = target.options();
  MAVIS_CHECK_INPUT(initial_guess.IsFinite(), "vgicp: the initial guess is not finite");
  const Source src = PrepareSource(source_points, o);
  MAVIS_CHECK_INPUT(!src.points.empty(), "vgicp: the source has no finite point (of {})", source_points.size());

  VgicpResult result;
  Rigid3d t = initial_guess;
  MeasurementSystem lin = Linearize(target, src, t);
  const double tol_rad = o.rotation_tolerance_deg * M_PI / 180.0;
  double damping = 1e-4;  // relative to the Hessian's largest diagonal entry
  const auto small = [&](const Vector6d& d) {
    return d.head<3>().norm() < tol_rad && d.tail<3>().norm() < o.translation_tolerance;
  };
  int rejected = 0;              // steps in a row that did not lower the cost
  bool rejected_near = false;    // the first of them was within 10× the tolerances (cost noise at the minimum)
  while (lin.count >= 6 && result.iterations < o.max_iterations) {
    const Matrix6d& h = lin.hessian;
    const Vector6d delta = -(h + damping * h.diagonal().maxCoeff() * Matrix6d::Identity()).ldlt().solve(lin.gradient);
    if (small(delta)) {  // the next step would move less than the tolerances: done, without taking it
      // Converged unless the step is small only because damping shrank a far step that raised the cost.
      result.converged = rejected == 0 || rejected_near;
      break;
    }
    const Rigid3d candidate = Plus(t, delta);
    MeasurementSystem next = Linearize(target, src, candidate);
    if (next.count >= 6 && next.cost <= lin.cost) {
      t = candidate;
      lin = std::move(next);
      damping = std::max(damping / 10, 1e-6);
      rejected = 0;
      ++result.iterations;
    } else {
      if (rejected == 0) rejected_near = small(delta / 10);
      if (++rejected == 10) break;  // no decrease even along the damped gradient
      damping = std::max(damping * 10, 1e-3);  // a rejected Gauss–Newton step: go well towards the gradient at once
    }
  }
  result.target_from_source = t;
  result.correspondences = lin.count;
  result.inlier_ratio = static_cast<double>(lin.count) / static_cast<double>(source_points.size());
  result.final_error = lin.count > 0 ? lin.cost / lin.count : 0.0;
  return result;
}

}  // namespace mavis
