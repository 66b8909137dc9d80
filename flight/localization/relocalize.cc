#include "flight/localization/relocalize.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <functional>
#include <utility>

#include <Eigen/Geometry>
#include <fmt/format.h>

#include "core/error.h"
#include "core/parallel.h"
#include "core/voxel.h"

namespace mavis {
namespace {

using Clock = std::chrono::steady_clock;

double Since(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

Eigen::Vector3i IndexOf(const Eigen::Vector3f& p, double inv_size) {
  return (p.cast<double>() * inv_size).array().floor().cast<int>();
}

// One centroid per voxel of `size`, in voxel-key order.
std::vector<Eigen::Vector3f> VoxelCentroids(const std::vector<Eigen::Vector3f>& points, double size) {
  const double inv = 1.0 / size;
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed;
  keyed.reserve(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (points[i].allFinite()) keyed.emplace_back(VoxelKey(IndexOf(points[i], inv)), static_cast<std::uint32_t>(i));
  }
  std::sort(keyed.begin(), keyed.end());
  std::vector<Eigen::Vector3f> out;
  for (std::size_t a = 0; a < keyed.size();) {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    std::size_t b = a;
    for (; b < keyed.size() && keyed[b].first == keyed[a].first; ++b) sum += points[keyed[b].second].cast<double>();
    out.push_back((sum / static_cast<double>(b - a)).cast<float>());
    a = b;
  }
  return out;
}

Eigen::Matrix3d Yaw(double yaw) { return Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }

// Scan points in [begin, end) (scan frame) that lie within `distance` of the plane of a map voxel,
// the point's own or a face neighbour, at `map_from_scan`.
std::size_t CountFit(const VgicpTargetMap& map, const std::vector<Eigen::Vector3f>& points, std::size_t begin,
                     std::size_t end, std::size_t stride, const Rigid3d& map_from_scan, double distance) {
  static const Eigen::Vector3i kNeighbours[7] = {{0, 0, 0}, {1, 0, 0}, {-1, 0, 0}, {0, 1, 0},
                                                 {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  const double size = map.options().voxel_size, inv = 1.0 / size;
  std::size_t fit = 0;
  for (std::size_t i = begin; i < end; i += stride) {
    const Eigen::Vector3d q = map_from_scan * points[i].cast<double>();
    const Eigen::Vector3i index = (q * inv).array().floor().cast<int>();
    for (const Eigen::Vector3i& offset : kNeighbours) {
      const int v = map.Find(index + offset);
      if (v < 0) continue;
      const Eigen::Vector3d d = q - map.mean(v);
      if (d.squaredNorm() < size * size && std::abs(map.normal(v).dot(d)) < distance) {
        ++fit;
        break;
      }
    }
  }
  return fit;
}

// The share of `points` that fit (CountFit), parallel over chunks (integer sums: deterministic).
double Fitness(const VgicpTargetMap& map, const std::vector<Eigen::Vector3f>& points, const Rigid3d& map_from_scan,
               double distance) {
  std::atomic<std::size_t> fit{0};
  ParallelFor(points.size(), [&](std::size_t begin, std::size_t end) {
    fit += CountFit(map, points, begin, end, 1, map_from_scan, distance);
  }, 512);
  return points.empty() ? 0.0 : static_cast<double>(fit.load()) / static_cast<double>(points.size());
}

// The map's floor and roof: the lowest and highest heights (0.1 m bins of voxel means) with at least a
// tenth as many horizontal-surface voxels as the most common height.
std::pair<double, double> FloorAndRoof(const VgicpTargetMap& map, double horizontal_normal_z) {
  constexpr double kBin = 0.1;
  double lo = INFINITY, hi = -INFINITY;
  for (std::size_t v = 0; v < map.num_voxels(); ++v) {
    if (std::abs(map.normal(static_cast<int>(v)).z()) < horizontal_normal_z) continue;
    lo = std::min(lo, map.mean(static_cast<int>(v)).z());
    hi = std::max(hi, map.mean(static_cast<int>(v)).z());
  }
  MAVIS_CHECK_INPUT(std::isfinite(lo), "relocalizer: the map has no horizontal surface (floor) in its {} voxels",
                    map.num_voxels());
  std::vector<int> count(static_cast<std::size_t>((hi - lo) / kBin) + 1, 0);
  for (std::size_t v = 0; v < map.num_voxels(); ++v) {
    if (std::abs(map.normal(static_cast<int>(v)).z()) < horizontal_normal_z) continue;
    ++count[static_cast<std::size_t>((map.mean(static_cast<int>(v)).z() - lo) / kBin)];
  }
  const int most = *std::max_element(count.begin(), count.end());
  std::size_t first = 0, last = count.size() - 1;
  while (10 * count[first] < most) ++first;
  while (10 * count[last] < most) --last;
  return {lo + (first + 0.5) * kBin, lo + (last + 0.5) * kBin};
}

// A cell of the search at one level of the pyramid: translations i .. i + 2^level - 1 (x cells),
// j .. j + 2^level - 1 (y cells), yaw step a; `score` is the sum of the level's max-grid over the
// projected scan points (an upper bound of every pose the cell covers at level 0).
struct Candidate {
  int score = 0;
  int level = 0;
  int a = 0, i = 0, j = 0;
};

// The best leaves found, at most one within distinct_distance and distinct_deg of another, best first;
// ties are broken by (yaw step, y cell, x cell), so the set does not depend on the search order.
class Pool {
 public:
  Pool(std::size_t capacity, double distinct_cells, double distinct_steps, int yaw_steps)
      : capacity_(capacity), distinct_cells_(distinct_cells), distinct_steps_(distinct_steps), yaw_steps_(yaw_steps) {}

  static bool Better(const Candidate& x, const Candidate& y) {
    if (x.score != y.score) return x.score > y.score;
    if (x.a != y.a) return x.a < y.a;
    return x.j != y.j ? x.j < y.j : x.i < y.i;
  }
  bool Same(const Candidate& x, const Candidate& y) const {
    const int da = std::abs(x.a - y.a);
    return std::hypot(x.i - y.i, x.j - y.j) < distinct_cells_ && std::min(da, yaw_steps_ - da) < distinct_steps_;
  }
  // A leaf must score above this to enter (min_score - 1 until the pool is full).
  int Threshold(int floor) const { return items_.size() == capacity_ ? std::max(floor, items_.back().score) : floor; }
  void Insert(const Candidate& c) {
    if (items_.size() == capacity_ && !Better(c, items_.back())) return;
    for (const Candidate& other : items_) {
      if (Same(other, c) && !Better(c, other)) return;
    }
    std::erase_if(items_, [&](const Candidate& other) { return Same(other, c); });
    items_.insert(std::upper_bound(items_.begin(), items_.end(), c, Better), c);
    if (items_.size() > capacity_) items_.pop_back();
  }
  const std::vector<Candidate>& items() const { return items_; }

 private:
  std::size_t capacity_;
  double distinct_cells_, distinct_steps_;
  int yaw_steps_;
  std::vector<Candidate> items_;
};

}  // namespace

void RelocalizerOptions::Check() const {
  const auto positive = [](double v, const char* name) {
    MAVIS_CHECK_INPUT(v > 0 && std::isfinite(v), "relocalizer options: {} must be > 0, got {}", name, v);
  };
  MAVIS_CHECK_INPUT(grid_resolution >= 0.02 && grid_resolution <= 2,
                    "relocalizer options: grid_resolution must be in [0.02, 2] m, got {}", grid_resolution);
  positive(grid_sigma, "grid_sigma");
  MAVIS_CHECK_INPUT(grid_sigma <= 5 * grid_resolution,
                    "relocalizer options: grid_sigma {} m must be <= 5 grid_resolution ({} m)", grid_sigma,
                    5 * grid_resolution);
  MAVIS_CHECK_INPUT(std::isfinite(structure_min_height) && std::isfinite(structure_max_height) &&
                        structure_min_height < structure_max_height,
                    "relocalizer options: structure_min_height {} m must be below structure_max_height {} m",
                    structure_min_height, structure_max_height);
  MAVIS_CHECK_INPUT(horizontal_normal_z > 0 && horizontal_normal_z <= 1,
                    "relocalizer options: horizontal_normal_z must be in (0, 1], got {}", horizontal_normal_z);
  MAVIS_CHECK_INPUT(min_structure_points >= 1, "relocalizer options: min_structure_points must be >= 1, got {}",
                    min_structure_points);
  MAVIS_CHECK_INPUT(levels >= 1 && levels <= 12, "relocalizer options: levels must be in [1, 12], got {}", levels);
  MAVIS_CHECK_INPUT(std::isfinite(scan_min_z) && std::isfinite(scan_max_z) && scan_min_z < scan_max_z,
                    "relocalizer options: scan_min_z {} m must be below scan_max_z {} m", scan_min_z, scan_max_z);
  MAVIS_CHECK_INPUT(max_range > grid_resolution && max_range <= 500,
                    "relocalizer options: max_range must be in (grid_resolution, 500] m, got {}", max_range);
  MAVIS_CHECK_INPUT(max_match_points >= 10, "relocalizer options: max_match_points must be >= 10, got {}", max_match_points);
  MAVIS_CHECK_INPUT(min_score > 0 && min_score < 1, "relocalizer options: min_score must be in (0, 1), got {}", min_score);
  MAVIS_CHECK_INPUT(hypotheses >= 1 && hypotheses <= 64, "relocalizer options: hypotheses must be in [1, 64], got {}",
                    hypotheses);
  positive(distinct_distance, "distinct_distance");
  MAVIS_CHECK_INPUT(distinct_deg > 0 && distinct_deg <= 180, "relocalizer options: distinct_deg must be in (0, 180], got {}",
                    distinct_deg);
  positive(z_step, "z_step");
  vgicp.Check();
  positive(scan_voxel, "scan_voxel");
  positive(fitness_distance, "fitness_distance");
  MAVIS_CHECK_INPUT(min_fitness >= 0 && min_fitness <= 1, "relocalizer options: min_fitness must be in [0, 1], got {}",
                    min_fitness);
  MAVIS_CHECK_INPUT(min_fitness_margin >= 0 && min_fitness_margin <= 1,
                    "relocalizer options: min_fitness_margin must be in [0, 1], got {}", min_fitness_margin);
  MAVIS_CHECK_INPUT(min_misfit_ratio >= 1 && std::isfinite(min_misfit_ratio),
                    "relocalizer options: min_misfit_ratio must be >= 1, got {}", min_misfit_ratio);
}

struct Relocalizer::Index {
  Index(const RelocalizerOptions& o, VgicpTargetMap map) : options(o), vgicp(std::move(map)) {}
  RelocalizerOptions options;
  VgicpTargetMap vgicp;
  double floor_z = 0.0, roof_z = 0.0;
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();  // world x, y of the grid's corner (cell (0, 0) spans origin .. origin + resolution)
  int width = 0, height = 0;  // cells of the search window (the map's x, y bounds)
  int pad = 0;              // cells of zero margin around it in every max-grid (max_range + the largest window)
  int stride = 0;           // width + 2 pad
  std::size_t structure_cells = 0;
  std::vector<std::vector<std::uint8_t>> grids;  // level h: max of the likelihood over 2^h x 2^h cells, padded

  // Sum of level `h`'s grid over the scan offsets at translation cell (i, j).
  int Score(int h, const std::int32_t* offsets, std::size_t n, int i, int j) const {
    const std::uint8_t* g = grids[h].data() + static_cast<std::ptrdiff_t>(j + pad) * stride + (i + pad);
    int sum = 0;
    for (std::size_t k = 0; k < n; ++k) sum += g[offsets[k]];
    return sum;
  }
};

Relocalizer::Relocalizer(const std::vector<Eigen::Vector3f>& map_points, const RelocalizerOptions& options) {
  options.Check();
  auto index = std::make_unique<Index>(options, VgicpTargetMap(map_points, options.vgicp));
  Index& x = *index;
  MAVIS_CHECK_INPUT(x.vgicp.num_voxels() >= 100, "relocalizer: the map has {} voxels of {} m (of {} points), too few to index",
                    x.vgicp.num_voxels(), options.vgicp.voxel_size, map_points.size());
  std::tie(x.floor_z, x.roof_z) = FloorAndRoof(x.vgicp, options.horizontal_normal_z);

  // The search window: the map's x, y bounds.
  Eigen::Vector2f lo = Eigen::Vector2f::Constant(INFINITY), hi = -lo;
  for (const Eigen::Vector3f& p : map_points) {
    if (!p.allFinite()) continue;
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  }
  const double r = options.grid_resolution;
  x.origin = lo.cast<double>();
  x.width = static_cast<int>(std::floor((hi.x() - lo.x()) / r)) + 1;
  x.height = static_cast<int>(std::floor((hi.y() - lo.y()) / r)) + 1;
  MAVIS_CHECK_INPUT(static_cast<double>(x.width) * x.height <= 1e8,
                    "relocalizer: the map spans {} x {} cells of {} m, too many (raise grid_resolution)", x.width,
                    x.height, r);

  // Structure cells: map points in the height band whose voxel is not a horizontal surface.
  std::vector<int> count(static_cast<std::size_t>(x.width) * x.height, 0);
  const double z_lo = x.floor_z + options.structure_min_height, z_hi = x.floor_z + options.structure_max_height;
  const double inv_voxel = 1.0 / options.vgicp.voxel_size;
  ParallelFor(map_points.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t k = begin; k < end; ++k) {
      const Eigen::Vector3f& p = map_points[k];
      if (!p.allFinite() || p.z() < z_lo || p.z() > z_hi) continue;
      const int v = x.vgicp.Find(IndexOf(p, inv_voxel));
      if (v >= 0 && std::abs(x.vgicp.normal(v).z()) >= options.horizontal_normal_z) continue;
      const int i = std::clamp(static_cast<int>((p.x() - x.origin.x()) / r), 0, x.width - 1);
      const int j = std::clamp(static_cast<int>((p.y() - x.origin.y()) / r), 0, x.height - 1);
      std::atomic_ref<int>(count[static_cast<std::size_t>(j) * x.width + i]).fetch_add(1, std::memory_order_relaxed);
    }
  }, 4096);

  // Level 0: the likelihood exp(-d² / 2σ²) of the nearest structure cell, 0..255, in a zero margin.
  const int top = options.levels - 1;
  x.pad = static_cast<int>(std::ceil(options.max_range / r)) + 2 + (1 << top);
  x.stride = x.width + 2 * x.pad;
  const int rows = x.height + 2 * x.pad;
  const std::size_t cells = static_cast<std::size_t>(x.stride) * rows;
  std::vector<std::uint8_t> level0(cells, 0);
  const int reach = static_cast<int>(std::ceil(3 * options.grid_sigma / r));
  std::vector<std::uint8_t> kernel((2 * reach + 1) * (2 * reach + 1));
  for (int dy = -reach; dy <= reach; ++dy) {
    for (int dx = -reach; dx <= reach; ++dx) {
      const double d2 = (dx * dx + dy * dy) * r * r;
      kernel[(dy + reach) * (2 * reach + 1) + dx + reach] =
          static_cast<std::uint8_t>(std::lround(255.0 * std::exp(-d2 / (2 * options.grid_sigma * options.grid_sigma))));
    }
  }
  for (int j = 0; j < x.height; ++j) {
    for (int i = 0; i < x.width; ++i) {
      if (count[static_cast<std::size_t>(j) * x.width + i] < options.min_structure_points) continue;
      ++x.structure_cells;
      for (int dy = -reach; dy <= reach; ++dy) {
        std::uint8_t* row = level0.data() + static_cast<std::size_t>(j + dy + x.pad) * x.stride + (i + x.pad);
        for (int dx = -reach; dx <= reach; ++dx) {
          row[dx] = std::max(row[dx], kernel[(dy + reach) * (2 * reach + 1) + dx + reach]);
        }
      }
    }
  }
  MAVIS_CHECK_INPUT(x.structure_cells >= 10,
                    "relocalizer: the map has {} structure cells (non-horizontal surfaces {} .. {} m above its floor at "
                    "{:.2f} m), too few to relocalise in",
                    x.structure_cells, options.structure_min_height, options.structure_max_height, x.floor_z);
  // Level h: the max of level h-1 over the 2 x 2 block of its cells 2^(h-1) apart.
  x.grids.push_back(std::move(level0));
  for (int h = 1; h <= top; ++h) {
    const std::vector<std::uint8_t>& below = x.grids.back();
    std::vector<std::uint8_t> grid(cells, 0);
    const int s = 1 << (h - 1);
    ParallelFor(static_cast<std::size_t>(rows), [&](std::size_t begin, std::size_t end) {
      for (std::size_t y = begin; y < end; ++y) {
        const bool up = static_cast<int>(y) + s < rows;
        for (int c = 0; c < x.stride; ++c) {
          const std::size_t id = y * x.stride + c;
          std::uint8_t m = below[id];
          if (c + s < x.stride) m = std::max(m, below[id + s]);
          if (up) {
            m = std::max(m, below[id + static_cast<std::size_t>(s) * x.stride]);
            if (c + s < x.stride) m = std::max(m, below[id + static_cast<std::size_t>(s) * x.stride + s]);
          }
          grid[id] = m;
        }
      }
    }, 16);
    x.grids.push_back(std::move(grid));
  }
  index_ = std::move(index);
}

Relocalizer::~Relocalizer() = default;

const RelocalizerOptions& Relocalizer::options() const { return index_->options; }
std::size_t Relocalizer::num_structure_cells() const { return index_->structure_cells; }
double Relocalizer::floor_z() const { return index_->floor_z; }
double Relocalizer::roof_z() const { return index_->roof_z; }

RelocalizationResult Relocalizer::Relocalize(const std::vector<Eigen::Vector3f>& scan_points,
                                             const Eigen::Vector3d& gravity_in_scan) const {
  const auto start = Clock::now();
  const Index& x = *index_;
  const RelocalizerOptions& o = x.options;
  MAVIS_CHECK_INPUT(gravity_in_scan.allFinite() && gravity_in_scan.norm() > 1e-9,
                    "relocalize: gravity ({}, {}, {}) must be finite and non-zero", gravity_in_scan.x(),
                    gravity_in_scan.y(), gravity_in_scan.z());
  const std::vector<Eigen::Vector3f> vgicp_points = VoxelCentroids(scan_points, o.scan_voxel);
  MAVIS_CHECK_INPUT(!vgicp_points.empty(), "relocalize: the scan has no finite point (of {})", scan_points.size());
  RelocalizationResult result;
  const auto finish = [&](std::string reason) {
    result.reason = std::move(reason);
    result.seconds = Since(start);
    return result;
  };

  // Levelled frame: the sensor at the origin, z against gravity; only yaw and translation remain.
  const Eigen::Quaterniond level_from_scan = Eigen::Quaterniond::FromTwoVectors(-gravity_in_scan, Eigen::Vector3d::UnitZ());
  const Eigen::Matrix3f level = level_from_scan.toRotationMatrix().cast<float>();

  // The projected scan: levelled points in the height band and range, one centroid per grid cell.
  const double r = o.grid_resolution;
  std::vector<Eigen::Vector2d> projected;
  {
    std::vector<Eigen::Vector3f> band;
    for (const Eigen::Vector3f& p : scan_points) {
      if (!p.allFinite()) continue;
      const Eigen::Vector3f q = level * p;
      if (q.z() < o.scan_min_z || q.z() > o.scan_max_z || q.head<2>().norm() > o.max_range) continue;
      band.emplace_back(q.x(), q.y(), 0.0f);
    }
    const std::vector<Eigen::Vector3f> cells = VoxelCentroids(band, r);
    const std::size_t stride = (cells.size() + o.max_match_points - 1) / o.max_match_points;
    for (std::size_t k = 0; k < cells.size(); k += std::max<std::size_t>(stride, 1)) projected.emplace_back(cells[k].x(), cells[k].y());
  }
  result.scan_points = static_cast<int>(projected.size());
  if (projected.size() < 10) {
    return finish(fmt::format("only {} scan points between {} and {} m of the sensor's height", projected.size(),
                              o.scan_min_z, o.scan_max_z));
  }
  double range = r;
  for (const Eigen::Vector2d& p : projected) range = std::max(range, p.norm());

  // Yaw steps: the farthest point moves at most one cell between two (Hess et al. 2016, eq. 7).
  const int steps = static_cast<int>(std::ceil(2 * M_PI / std::acos(1.0 - r * r / (2 * range * range))));
  result.yaw_steps = steps;
  const std::size_t n = projected.size();
  std::vector<std::int32_t> offsets(static_cast<std::size_t>(steps) * n);
  ParallelFor(static_cast<std::size_t>(steps), [&](std::size_t begin, std::size_t end) {
    for (std::size_t a = begin; a < end; ++a) {
      const double yaw = 2 * M_PI * static_cast<double>(a) / steps, c = std::cos(yaw), s = std::sin(yaw);
      std::int32_t* out = offsets.data() + a * n;
      for (std::size_t k = 0; k < n; ++k) {
        const Eigen::Vector2d& p = projected[k];
        const long dx = std::lround((c * p.x() - s * p.y()) / r), dy = std::lround((s * p.x() + c * p.y()) / r);
        out[k] = static_cast<std::int32_t>(dy * x.stride + dx);
      }
    }
  }, 16);

  // Roots: every yaw step and every cell of the top level.
  const int top = o.levels - 1, root = 1 << top;
  const int nx = (x.width + root - 1) / root, ny = (x.height + root - 1) / root;
  const int floor_score = static_cast<int>(std::ceil(o.min_score * 255.0 * static_cast<double>(n))) - 1;
  std::vector<Candidate> roots(static_cast<std::size_t>(steps) * nx * ny);
  ParallelFor(static_cast<std::size_t>(steps), [&](std::size_t begin, std::size_t end) {
    for (std::size_t a = begin; a < end; ++a) {
      for (int v = 0; v < ny; ++v) {
        for (int u = 0; u < nx; ++u) {
          Candidate& c = roots[(a * ny + v) * nx + u];
          c = {x.Score(top, offsets.data() + a * n, n, u * root, v * root), top, static_cast<int>(a), u * root, v * root};
        }
      }
    }
  }, 8);
  std::int64_t nodes = static_cast<std::int64_t>(roots.size());
  std::erase_if(roots, [&](const Candidate& c) { return c.score <= floor_score; });
  std::sort(roots.begin(), roots.end(), Pool::Better);

  // Depth-first branch and bound below each root, best child first, pruning every cell whose bound does
  // not beat the pool's worst entry (or min_score). Roots go in batches of fixed sizes (1, 2, 4, ... 64)
  // searched in parallel, each with its own pool against the pool of all earlier batches: the result
  // does not depend on the thread count.
  const double distinct_cells = o.distinct_distance / r, distinct_steps = o.distinct_deg / 360.0 * steps;
  const auto make_pool = [&] { return Pool(static_cast<std::size_t>(o.hypotheses), distinct_cells, distinct_steps, steps); };
  Pool pool = make_pool();
  const std::function<void(const Candidate&, Pool&, int, std::int64_t&)> search =
      [&](const Candidate& c, Pool& local, int bound, std::int64_t& scored) {
        if (c.level == 0) {
          local.Insert(c);
          return;
        }
        const int h = c.level - 1, s = 1 << h;
        Candidate children[4];
        int count = 0;
        for (int dy = 0; dy < 2; ++dy) {
          for (int dx = 0; dx < 2; ++dx) {
            const int i = c.i + dx * s, j = c.j + dy * s;
            if (i >= x.width || j >= x.height) continue;
            children[count++] = {x.Score(h, offsets.data() + static_cast<std::size_t>(c.a) * n, n, i, j), h, c.a, i, j};
          }
        }
        scored += count;
        for (int k = 1; k < count; ++k) {  // insertion sort, best first
          for (int m = k; m > 0 && Pool::Better(children[m], children[m - 1]); --m) std::swap(children[m], children[m - 1]);
        }
        for (int k = 0; k < count; ++k) {
          if (children[k].score <= local.Threshold(bound)) break;
          search(children[k], local, bound, scored);
        }
      };
  for (std::size_t next = 0, batch = 1; next < roots.size(); next += batch, batch = std::min<std::size_t>(2 * batch, 64)) {
    const int bound = pool.Threshold(floor_score);
    if (roots[next].score <= bound) break;
    const std::size_t size = std::min(batch, roots.size() - next);
    std::vector<Pool> pools(size, make_pool());
    std::vector<std::int64_t> scored(size, 0);
    ParallelFor(size, [&](std::size_t begin, std::size_t end) {
      for (std::size_t b = begin; b < end; ++b) {
        if (roots[next + b].score > bound) search(roots[next + b], pools[b], bound, scored[b]);
      }
    }, 1);
    for (std::size_t b = 0; b < size; ++b) {
      for (const Candidate& c : pools[b].items()) pool.Insert(c);
      nodes += scored[b];
    }
  }
  result.nodes = nodes;
  result.match_seconds = Since(start);
  if (pool.items().empty()) return finish(fmt::format("no pose scores min_score {:.2f} in the 2-D match", o.min_score));

  // Each hypothesis: z from a 1-D search (the share of a subsample of the scan that fits, every z_step
  // between the map's floor and roof), then VGICP and the fitness. The refined poses are compared again
  // (two may end at the same pose).
  struct Refined {
    Rigid3d pose;
    double fitness;
    const Candidate* from;
  };
  const double to_score = 1.0 / (255.0 * static_cast<double>(n));
  constexpr std::size_t kZSearchPoints = 1000;  // the fit peaks sharply at the right z (3-4 x its neighbours)
  const std::size_t sample_stride = std::max<std::size_t>(1, vgicp_points.size() / kZSearchPoints);
  const int z_steps = static_cast<int>(std::floor((x.roof_z - x.floor_z) / o.z_step)) + 1;
  std::vector<Refined> refined;
  for (const Candidate& c : pool.items()) {
    const Eigen::Quaterniond rotation = Eigen::Quaterniond(Yaw(2 * M_PI * c.a / steps)) * level_from_scan;
    const Eigen::Vector2d xy = x.origin + (Eigen::Vector2d(c.i, c.j) + Eigen::Vector2d::Constant(0.5)) * r;
    std::vector<std::size_t> fit(static_cast<std::size_t>(z_steps), 0);
    ParallelFor(fit.size(), [&](std::size_t begin, std::size_t end) {
      for (std::size_t k = begin; k < end; ++k) {
        const Rigid3d guess(rotation, Eigen::Vector3d(xy.x(), xy.y(), x.floor_z + static_cast<double>(k) * o.z_step));
        fit[k] = CountFit(x.vgicp, vgicp_points, 0, vgicp_points.size(), sample_stride, guess,
                          std::max(o.fitness_distance, o.z_step));
      }
    }, 4);
    const std::size_t best_z = static_cast<std::size_t>(std::max_element(fit.begin(), fit.end()) - fit.begin());
    const Rigid3d guess(rotation, Eigen::Vector3d(xy.x(), xy.y(), x.floor_z + static_cast<double>(best_z) * o.z_step));
    const VgicpResult registered = Register(x.vgicp, vgicp_points, guess);
    refined.push_back({registered.target_from_source,
                       Fitness(x.vgicp, vgicp_points, registered.target_from_source, o.fitness_distance), &c});
  }
  std::stable_sort(refined.begin(), refined.end(), [](const Refined& a, const Refined& b) { return a.fitness > b.fitness; });
  const Refined& best = refined.front();
  for (std::size_t i = 1; i < refined.size(); ++i) {
    const bool same = (refined[i].pose.translation - best.pose.translation).norm() < o.distinct_distance &&
                      RotationAngleDeg(refined[i].pose.rotation, best.pose.rotation) < o.distinct_deg;
    if (!same) {
      result.second_fitness = refined[i].fitness;
      break;
    }
  }
  result.map_from_scan = best.pose;
  result.fitness = best.fitness;
  // 2-D scores: the best of the hypotheses that ended at the chosen pose (a side lobe of the right match
  // may converge there too), and the best of the others.
  for (const Refined& f : refined) {
    const bool same = (f.pose.translation - best.pose.translation).norm() < o.distinct_distance &&
                      RotationAngleDeg(f.pose.rotation, best.pose.rotation) < o.distinct_deg;
    double& score = same ? result.match_score : result.second_match_score;
    score = std::max(score, f.from->score * to_score);
  }
  if (best.fitness < o.min_fitness) {
    return finish(fmt::format("fitness {:.3f} below min_fitness {:.3f}", best.fitness, o.min_fitness));
  }
  if (best.fitness - result.second_fitness < o.min_fitness_margin ||
      1.0 - result.second_fitness < o.min_misfit_ratio * (1.0 - best.fitness)) {
    return finish(fmt::format("ambiguous: a distinct pose fits {:.4f} against the best {:.4f} (min_fitness_margin {}, "
                              "min_misfit_ratio {})",
                              result.second_fitness, best.fitness, o.min_fitness_margin, o.min_misfit_ratio));
  }
  result.accepted = true;
  return finish("accepted");
}

}  // namespace mavis
