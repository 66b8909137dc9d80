// PCL's templates are compiled here, not taken from the prebuilt libraries: those are not built with
// our -march, so their Eigen members are laid out differently (the prebuilt OpenMP feature
// estimators corrupted the heap when called from here).
#define PCL_NO_PRECOMPILE

#include "flight/localization/relocalize.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <utility>

#include <Eigen/Geometry>
#include <fmt/format.h>
#include <pcl/features/fpfh_omp.h>
#include <pcl/features/normal_3d_omp.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>

#include "core/error.h"
#include "core/parallel.h"
#include "core/voxel.h"

namespace mavis {
namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;
using Normals = pcl::PointCloud<pcl::Normal>;
using Features = pcl::PointCloud<pcl::FPFHSignature33>;

constexpr int kFpfhBins = 11;  // PCL's FPFH: three 11-bin histograms; bin 5 holds the angle 0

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

double WrapAngle(double a) { return std::remainder(a, 2 * M_PI); }

// Keypoints of a thinned cloud: points whose FPFH is not that of a plane's interior, with their
// (oriented) normals and descriptors.
struct Keypoints {
  std::vector<Eigen::Vector3f> points, normals;
  Features::Ptr features = std::make_shared<Features>();
};

// `orient` may flip normals after PCL turned them towards the origin (the sensor, for a scan).
template <typename Orient>
Keypoints FindKeypoints(const std::vector<Eigen::Vector3f>& thinned, const RelocalizerOptions& o, Orient&& orient) {
  auto cloud = std::make_shared<Cloud>();
  cloud->reserve(thinned.size());
  for (const Eigen::Vector3f& p : thinned) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  Keypoints k;
  if (cloud->size() < 3) return k;
  auto normals = std::make_shared<Normals>();
  {
    pcl::NormalEstimationOMP<pcl::PointXYZ, pcl::Normal> estimation(static_cast<unsigned>(NumThreads()));
    estimation.setInputCloud(cloud);
    estimation.setSearchMethod(std::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
    estimation.setRadiusSearch(o.normal_radius);
    estimation.compute(*normals);
  }
  orient(*cloud, *normals);
  // FPFH over the points with a normal only (PCL leaves NaN where fewer than 3 neighbours were found).
  auto valid = std::make_shared<Cloud>();
  auto valid_normals = std::make_shared<Normals>();
  for (std::size_t i = 0; i < cloud->size(); ++i) {
    const pcl::Normal& n = (*normals)[i];
    if (std::isfinite(n.normal_x) && std::isfinite(n.normal_y) && std::isfinite(n.normal_z)) {
      valid->push_back((*cloud)[i]);
      valid_normals->push_back(n);
    }
  }
  if (valid->size() < 3) return k;
  Features all;
  pcl::FPFHEstimationOMP<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> fpfh(static_cast<unsigned>(NumThreads()));
  fpfh.setInputCloud(valid);
  fpfh.setInputNormals(valid_normals);
  fpfh.setSearchMethod(std::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
  fpfh.setRadiusSearch(o.feature_radius);
  fpfh.compute(all);
  for (std::size_t i = 0; i < valid->size(); ++i) {
    const float* h = all[i].histogram;
    float sum = 0.0f;
    for (int b = 0; b < 3 * kFpfhBins; ++b) sum += h[b];
    if (!std::isfinite(sum) || sum <= 0.0f) continue;
    const float planar = h[5] + h[kFpfhBins + 5] + h[2 * kFpfhBins + 5];
    if (planar >= o.max_planar_share * sum) continue;
    const pcl::PointXYZ& p = (*valid)[i];
    const pcl::Normal& n = (*valid_normals)[i];
    k.points.emplace_back(p.x, p.y, p.z);
    k.normals.emplace_back(n.normal_x, n.normal_y, n.normal_z);
    k.features->push_back(all[i]);
  }
  return k;
}

// A map has no sensor to face: a normal is turned towards the side along which it runs longer
// through empty voxels of the thinned map inside the map's bounds (the observed, free side: out of
// a column, into the hall from a wall, up from the floor).
void OrientTowardsFreeSpace(const Cloud& cloud, Normals& normals, double voxel, int steps) {
  std::vector<Eigen::Vector3i> occupied(cloud.size());
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(INFINITY), hi = -lo;
  const double inv = 1.0 / voxel;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Eigen::Vector3f p = cloud[i].getVector3fMap();
    occupied[i] = IndexOf(p, inv);
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const VoxelTable table(occupied);
  const auto free_run = [&](const Eigen::Vector3f& p, const Eigen::Vector3f& d) {
    int run = 0;
    for (int s = 1; s <= steps; ++s, ++run) {
      const Eigen::Vector3f q = p + d * static_cast<float>(s * voxel);
      if ((q.array() < lo.array()).any() || (q.array() > hi.array()).any()) break;
      if (table.Find(IndexOf(q, inv)) >= 0) break;
    }
    return run;
  };
  ParallelFor(cloud.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      Eigen::Map<Eigen::Vector3f> n = normals[i].getNormalVector3fMap();
      if (!n.allFinite()) continue;
      const Eigen::Vector3f p = cloud[i].getVector3fMap();
      if (free_run(p, -n) > free_run(p, n)) n = -n;
    }
  }, 1024);
}

// Share of `points` (scan frame) that lie within `distance` of the plane of a map voxel, the point's
// own or a face neighbour, at `map_from_scan`.
double Fitness(const VgicpTargetMap& map, const std::vector<Eigen::Vector3f>& points, const Rigid3d& map_from_scan,
               double distance) {
  static const Eigen::Vector3i kNeighbours[7] = {{0, 0, 0}, {1, 0, 0}, {-1, 0, 0}, {0, 1, 0},
                                                 {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  const double size = map.options().voxel_size, inv = 1.0 / size;
  std::atomic<std::size_t> fit{0};
  ParallelFor(points.size(), [&](std::size_t begin, std::size_t end) {
    std::size_t local = 0;
    for (std::size_t i = begin; i < end; ++i) {
      const Eigen::Vector3d q = map_from_scan * points[i].cast<double>();
      const Eigen::Vector3i index = (q * inv).array().floor().cast<int>();
      for (const Eigen::Vector3i& offset : kNeighbours) {
        const int v = map.Find(index + offset);
        if (v < 0) continue;
        const Eigen::Vector3d d = q - map.mean(v);
        if (d.squaredNorm() < size * size && std::abs(map.normal(v).dot(d)) < distance) {
          ++local;
          break;
        }
      }
    }
    fit += local;
  }, 512);
  return points.empty() ? 0.0 : static_cast<double>(fit.load()) / static_cast<double>(points.size());
}

// A 4-DoF hypothesis map_from_level = (Rz(yaw), t); `order` breaks ties of the score.
struct Hypothesis {
  double yaw = 0.0;
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  int score = 0;
  int votes = 0;  // the peak it came from
  std::uint64_t order = 0;
};

bool Better(const Hypothesis& a, const Hypothesis& b) { return a.score != b.score ? a.score > b.score : a.order < b.order; }

// The best hypotheses seen, at most one within distinct_distance and distinct_deg of another.
class Pool {
 public:
  Pool(std::size_t capacity, const RelocalizerOptions& o)
      : capacity_(capacity), distance_(o.distinct_distance), angle_(o.distinct_deg * M_PI / 180.0) {}

  bool Same(const Hypothesis& a, const Hypothesis& b) const {
    return (a.t - b.t).norm() < distance_ && std::abs(WrapAngle(a.yaw - b.yaw)) < angle_;
  }
  void Insert(const Hypothesis& h) {
    if (items_.size() == capacity_ && !Better(h, items_.back())) return;
    for (const Hypothesis& other : items_) {
      if (Same(other, h) && !Better(h, other)) return;
    }
    std::erase_if(items_, [&](const Hypothesis& other) { return Same(other, h); });
    items_.insert(std::upper_bound(items_.begin(), items_.end(), h, Better), h);
    if (items_.size() > capacity_) items_.pop_back();
  }
  const std::vector<Hypothesis>& items() const { return items_; }

 private:
  std::size_t capacity_;
  double distance_, angle_;
  std::vector<Hypothesis> items_;  // best first
};

// Feature matches grouped by scan keypoint: keypoint k's candidates are [start[k], start[k + 1]).
// Headings: the unit horizontal direction of a normal, NaN where the normal is too steep to fix yaw.
struct Matches {
  std::vector<Eigen::Vector3d> scan;     // per keypoint, levelled
  std::vector<Eigen::Vector2d> scan_heading;
  std::vector<int> start;
  std::vector<Eigen::Vector3d> map;      // per match
  std::vector<Eigen::Vector2d> map_heading;
};

Eigen::Vector2d Heading(const Eigen::Vector3f& normal, double max_z) {
  if (std::abs(normal.z()) > max_z) return Eigen::Vector2d::Constant(NAN);
  return normal.head<2>().cast<double>().normalized();
}

// Keypoints agreeing with (yaw, t): each counts once, with its candidate nearest to where it lands.
template <typename Fn>
int ForEachInlier(const Matches& m, double yaw, const Eigen::Vector3d& t, double distance, Fn&& fn) {
  const Eigen::Matrix3d r = Yaw(yaw);
  const double d2 = distance * distance;
  int count = 0;
  for (std::size_t k = 0; k + 1 < m.start.size(); ++k) {
    const Eigen::Vector3d q = r * m.scan[k] + t;
    int best = -1;
    double best_d2 = d2;
    for (int j = m.start[k]; j < m.start[k + 1]; ++j) {
      const double e = (q - m.map[j]).squaredNorm();
      if (e < best_d2) best_d2 = e, best = j;
    }
    if (best >= 0) {
      ++count;
      fn(k, best);
    }
  }
  return count;
}

// Least-squares yaw and translation from the hypothesis' inliers (2-D Kabsch in x, y; mean in z),
// repeated while the inliers change; the score becomes the inlier count.
Hypothesis RefineHypothesis(const Matches& m, Hypothesis h, double distance) {
  h.score = ForEachInlier(m, h.yaw, h.t, distance, [](std::size_t, int) {});
  for (int round = 0; round < 5; ++round) {
    std::vector<std::pair<int, int>> pairs;
    ForEachInlier(m, h.yaw, h.t, distance, [&](std::size_t k, int j) { pairs.emplace_back(static_cast<int>(k), j); });
    if (pairs.size() < 3) break;
    Eigen::Vector3d cs = Eigen::Vector3d::Zero(), cm = Eigen::Vector3d::Zero();
    for (const auto& [k, j] : pairs) cs += m.scan[k], cm += m.map[j];
    cs /= static_cast<double>(pairs.size());
    cm /= static_cast<double>(pairs.size());
    double sin_sum = 0.0, cos_sum = 0.0;
    for (const auto& [k, j] : pairs) {
      const Eigen::Vector3d a = m.scan[k] - cs, b = m.map[j] - cm;
      sin_sum += a.x() * b.y() - a.y() * b.x();
      cos_sum += a.x() * b.x() + a.y() * b.y();
    }
    Hypothesis next = h;
    next.yaw = std::atan2(sin_sum, cos_sum);
    next.t = cm - Yaw(next.yaw) * cs;
    next.score = ForEachInlier(m, next.yaw, next.t, distance, [](std::size_t, int) {});
    if (next.score < h.score) break;
    const bool moved = (next.t - h.t).norm() > 1e-4 || std::abs(WrapAngle(next.yaw - h.yaw)) > 1e-6;
    h = next;
    if (!moved) break;
  }
  return h;
}

// Exhaustive consensus over yaw (options' header comment): per yaw step its best cells, then the
// best distinct peaks over all steps, each refined by least squares. Votes are confined to the map's
// bounds `lo`..`hi` (the sensor is inside the map).
std::vector<Hypothesis> Vote(const Matches& m, const RelocalizerOptions& o, const Eigen::Vector3d& lo,
                             const Eigen::Vector3d& hi) {
  const double cell = o.vote_cell;
  const Eigen::Vector3i dims = ((hi - lo) / cell).array().ceil().cast<int>() + 1;
  const std::size_t cells = static_cast<std::size_t>(dims.x()) * dims.y() * dims.z();
  const int steps = static_cast<int>(std::lround(360.0 / o.yaw_step_deg));
  const double min_cos = std::cos(o.normal_yaw_tolerance_deg * M_PI / 180.0);
  const std::size_t per_step = static_cast<std::size_t>(o.candidates);
  std::vector<std::vector<Hypothesis>> peaks(steps);
  ParallelFor(static_cast<std::size_t>(steps), [&](std::size_t begin, std::size_t end) {
    std::vector<std::int32_t> count(cells, 0), voter(cells, -1);
    std::vector<std::uint32_t> touched;
    for (std::size_t a = begin; a < end; ++a) {
      const double yaw = WrapAngle(static_cast<double>(a) * 2 * M_PI / steps);
      const Eigen::Matrix3d r = Yaw(yaw);
      const Eigen::Matrix2d r2 = r.topLeftCorner<2, 2>();
      for (std::size_t k = 0; k + 1 < m.start.size(); ++k) {
        if (std::isnan(m.scan_heading[k].x())) continue;
        const Eigen::Vector2d heading = r2 * m.scan_heading[k];
        const Eigen::Vector3d rs = r * m.scan[k];
        for (int j = m.start[k]; j < m.start[k + 1]; ++j) {
          if (!(heading.dot(m.map_heading[j]) >= min_cos)) continue;  // NaN heading: false
          const Eigen::Vector3d u = (m.map[j] - rs - lo) / cell - Eigen::Vector3d::Constant(0.5);
          const Eigen::Vector3i base = u.array().floor().cast<int>();
          for (int c = 0; c < 8; ++c) {
            const Eigen::Vector3i v = base + Eigen::Vector3i(c & 1, (c >> 1) & 1, c >> 2);
            if ((v.array() < 0).any() || (v.array() >= dims.array()).any()) continue;
            const std::size_t id = (static_cast<std::size_t>(v.z()) * dims.y() + v.y()) * dims.x() + v.x();
            if (voter[id] == static_cast<std::int32_t>(k)) continue;
            voter[id] = static_cast<std::int32_t>(k);
            if (count[id]++ == 0) touched.push_back(static_cast<std::uint32_t>(id));
          }
        }
      }
      std::vector<Hypothesis>& best = peaks[a];
      for (const std::uint32_t id : touched) {
        Hypothesis h;
        h.score = h.votes = count[id];
        h.order = a * cells + id;
        if (h.score < 3 || (best.size() == per_step && !Better(h, best.back()))) continue;
        const Eigen::Vector3i v(static_cast<int>(id % dims.x()), static_cast<int>(id / dims.x() % dims.y()),
                                static_cast<int>(id / dims.x() / dims.y()));
        h.yaw = yaw;
        h.t = lo + v.cast<double>() * cell + Eigen::Vector3d::Constant(cell);  // the 2 x 2 x 2 block's centre
        best.insert(std::upper_bound(best.begin(), best.end(), h, Better), h);
        if (best.size() > per_step) best.pop_back();
      }
      for (const std::uint32_t id : touched) count[id] = 0, voter[id] = -1;
      touched.clear();
    }
  }, 8);
  std::vector<Hypothesis> all;
  for (const std::vector<Hypothesis>& p : peaks) all.insert(all.end(), p.begin(), p.end());
  std::sort(all.begin(), all.end(), Better);
  Pool pool(2 * static_cast<std::size_t>(o.candidates), o);
  for (const Hypothesis& h : all) pool.Insert(h);
  Pool refined(static_cast<std::size_t>(o.candidates), o);
  for (const Hypothesis& h : pool.items()) {
    Hypothesis r = RefineHypothesis(m, h, o.inlier_distance);
    r.order = h.order;
    refined.Insert(r);
  }
  return refined.items();
}

using Clock = std::chrono::steady_clock;

}  // namespace

void RelocalizerOptions::Check() const {
  const auto positive = [](double v, const char* name) {
    MAVIS_CHECK_INPUT(v > 0 && std::isfinite(v), "relocalizer options: {} must be > 0, got {}", name, v);
  };
  positive(feature_voxel, "feature_voxel");
  positive(normal_radius, "normal_radius");
  positive(feature_radius, "feature_radius");
  MAVIS_CHECK_INPUT(feature_search_epsilon >= 0 && std::isfinite(feature_search_epsilon),
                    "relocalizer options: feature_search_epsilon must be >= 0, got {}", feature_search_epsilon);
  MAVIS_CHECK_INPUT(normal_radius >= feature_voxel,
                    "relocalizer options: normal_radius {} m must be >= feature_voxel {} m (a normal needs neighbours)",
                    normal_radius, feature_voxel);
  MAVIS_CHECK_INPUT(feature_radius > normal_radius,
                    "relocalizer options: feature_radius {} m must be > normal_radius {} m", feature_radius, normal_radius);
  MAVIS_CHECK_INPUT(max_planar_share > 0 && max_planar_share <= 1,
                    "relocalizer options: max_planar_share must be in (0, 1], got {}", max_planar_share);
  MAVIS_CHECK_INPUT(max_scan_features >= 3, "relocalizer options: max_scan_features must be >= 3, got {}", max_scan_features);
  MAVIS_CHECK_INPUT(feature_neighbors >= 1 && feature_neighbors <= 1000,
                    "relocalizer options: feature_neighbors must be in [1, 1000], got {}", feature_neighbors);
  MAVIS_CHECK_INPUT(max_normal_z_difference >= 0 && max_normal_z_difference <= 2,
                    "relocalizer options: max_normal_z_difference must be in [0, 2], got {}", max_normal_z_difference);
  MAVIS_CHECK_INPUT(yaw_step_deg >= 0.1 && yaw_step_deg <= 30, "relocalizer options: yaw_step_deg must be in [0.1, 30], got {}",
                    yaw_step_deg);
  MAVIS_CHECK_INPUT(normal_yaw_tolerance_deg > 0 && normal_yaw_tolerance_deg <= 180,
                    "relocalizer options: normal_yaw_tolerance_deg must be in (0, 180], got {}", normal_yaw_tolerance_deg);
  MAVIS_CHECK_INPUT(max_vote_normal_z >= 0 && max_vote_normal_z < 1,
                    "relocalizer options: max_vote_normal_z must be in [0, 1), got {}", max_vote_normal_z);
  MAVIS_CHECK_INPUT(vote_cell >= 0.05, "relocalizer options: vote_cell must be >= 0.05 m, got {}", vote_cell);
  positive(inlier_distance, "inlier_distance");
  MAVIS_CHECK_INPUT(candidates >= 1 && candidates <= 256, "relocalizer options: candidates must be in [1, 256], got {}",
                    candidates);
  MAVIS_CHECK_INPUT(hypotheses >= 1 && hypotheses <= candidates,
                    "relocalizer options: hypotheses must be in [1, candidates = {}], got {}", candidates, hypotheses);
  positive(coarse_fitness_distance, "coarse_fitness_distance");
  positive(distinct_distance, "distinct_distance");
  MAVIS_CHECK_INPUT(distinct_deg > 0 && distinct_deg <= 180, "relocalizer options: distinct_deg must be in (0, 180], got {}",
                    distinct_deg);
  vgicp.Check();
  positive(scan_voxel, "scan_voxel");
  positive(fitness_distance, "fitness_distance");
  MAVIS_CHECK_INPUT(min_fitness >= 0 && min_fitness <= 1, "relocalizer options: min_fitness must be in [0, 1], got {}",
                    min_fitness);
  MAVIS_CHECK_INPUT(min_fitness_margin >= 0 && min_fitness_margin <= 1,
                    "relocalizer options: min_fitness_margin must be in [0, 1], got {}", min_fitness_margin);
}

struct Relocalizer::Index {
  RelocalizerOptions options;
  VgicpTargetMap vgicp;
  Keypoints keypoints;
  Eigen::Vector3d lo, hi;  // bounds of the thinned map
  pcl::KdTreeFLANN<pcl::FPFHSignature33> tree;
};

Relocalizer::Relocalizer(const std::vector<Eigen::Vector3f>& map_points, const RelocalizerOptions& options) {
  options.Check();
  const std::vector<Eigen::Vector3f> thinned = VoxelCentroids(map_points, options.feature_voxel);
  MAVIS_CHECK_INPUT(thinned.size() >= 100, "relocalizer: the map has {} voxels of {} m (of {} points), too few to index",
                    thinned.size(), options.feature_voxel, map_points.size());
  const int steps = static_cast<int>(std::ceil(options.feature_radius / options.feature_voxel));
  Keypoints keypoints = FindKeypoints(thinned, options, [&](const Cloud& cloud, Normals& normals) {
    OrientTowardsFreeSpace(cloud, normals, options.feature_voxel, steps);
  });
  MAVIS_CHECK_INPUT(keypoints.points.size() >= 10,
                    "relocalizer: the map has {} keypoints (non-planar FPFH), too few to relocalise in",
                    keypoints.points.size());
  Eigen::Vector3f lo = thinned.front(), hi = thinned.front();
  for (const Eigen::Vector3f& p : thinned) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  index_ = std::unique_ptr<Index>(new Index{options, VgicpTargetMap(map_points, options.vgicp), std::move(keypoints),
                                            lo.cast<double>(), hi.cast<double>(), {}});
  index_->tree.setEpsilon(static_cast<float>(options.feature_search_epsilon));
  index_->tree.setInputCloud(index_->keypoints.features);
}

Relocalizer::~Relocalizer() = default;

const RelocalizerOptions& Relocalizer::options() const { return index_->options; }
std::size_t Relocalizer::num_map_keypoints() const { return index_->keypoints.points.size(); }

RelocalizationResult Relocalizer::Relocalize(const std::vector<Eigen::Vector3f>& scan_points,
                                             const Eigen::Vector3d& gravity_in_scan) const {
  const auto start = Clock::now();
  const RelocalizerOptions& o = index_->options;
  MAVIS_CHECK_INPUT(gravity_in_scan.allFinite() && gravity_in_scan.norm() > 1e-9,
                    "relocalize: gravity ({}, {}, {}) must be finite and non-zero", gravity_in_scan.x(),
                    gravity_in_scan.y(), gravity_in_scan.z());
  const std::vector<Eigen::Vector3f> vgicp_points = VoxelCentroids(scan_points, o.scan_voxel);
  MAVIS_CHECK_INPUT(!vgicp_points.empty(), "relocalize: the scan has no finite point (of {})", scan_points.size());
  RelocalizationResult result;
  const auto finish = [&](std::string reason) {
    result.reason = std::move(reason);
    result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
    return result;
  };

  // Levelled frame: the sensor at the origin, z against gravity; only yaw and translation remain.
  const Eigen::Quaterniond level_from_scan = Eigen::Quaterniond::FromTwoVectors(-gravity_in_scan, Eigen::Vector3d::UnitZ());
  const Eigen::Matrix3f level = level_from_scan.toRotationMatrix().cast<float>();
  std::vector<Eigen::Vector3f> levelled = VoxelCentroids(scan_points, o.feature_voxel);
  for (Eigen::Vector3f& p : levelled) p = level * p;
  const Keypoints scan = FindKeypoints(levelled, o, [](const Cloud&, Normals&) {});

  // Matches: the k nearest map descriptors of every (strided) scan keypoint, with levelled normals
  // of about the same tilt.
  const std::size_t stride = std::max<std::size_t>(1, (scan.points.size() + o.max_scan_features - 1) / o.max_scan_features);
  std::vector<std::size_t> used;
  for (std::size_t i = 0; i < scan.points.size(); i += stride) used.push_back(i);
  result.keypoints = static_cast<int>(used.size());
  if (used.size() < 3) return finish(fmt::format("only {} scan keypoints (non-planar FPFH)", used.size()));
  const Keypoints& map = index_->keypoints;
  const int k = std::min<int>(o.feature_neighbors, static_cast<int>(map.points.size()));
  std::vector<std::vector<int>> candidates(used.size());
  ParallelFor(used.size(), [&](std::size_t begin, std::size_t end) {
    std::vector<int> ids(k);
    std::vector<float> distances(k);
    for (std::size_t u = begin; u < end; ++u) {
      const std::size_t i = used[u];
      const int found = index_->tree.nearestKSearch((*scan.features)[i], k, ids, distances);
      for (int c = 0; c < found; ++c) {
        if (std::abs(scan.normals[i].z() - map.normals[ids[c]].z()) <= o.max_normal_z_difference) candidates[u].push_back(ids[c]);
      }
    }
  }, 16);
  Matches matches;
  for (std::size_t u = 0; u < used.size(); ++u) {
    if (candidates[u].empty()) continue;
    matches.scan.push_back(scan.points[used[u]].cast<double>());
    matches.scan_heading.push_back(Heading(scan.normals[used[u]], o.max_vote_normal_z));
    matches.start.push_back(static_cast<int>(matches.map.size()));
    for (const int id : candidates[u]) {
      matches.map.push_back(map.points[id].cast<double>());
      matches.map_heading.push_back(Heading(map.normals[id], o.max_vote_normal_z));
    }
  }
  matches.start.push_back(static_cast<int>(matches.map.size()));
  result.matches = static_cast<int>(matches.map.size());
  if (matches.scan.size() < 3) return finish(fmt::format("only {} scan keypoints have a match", matches.scan.size()));

  const std::vector<Hypothesis> hypotheses = Vote(matches, o, index_->lo, index_->hi);
  if (hypotheses.empty()) return finish("no pose has 3 agreeing keypoints");

  // The candidates ranked by a coarse fitness at their least-squares pose, the best refined by VGICP
  // and scored by the fitness; the refined poses are compared again (two may end at the same pose).
  struct Refined {
    Rigid3d pose;
    double fitness;
    const Hypothesis* from;
  };
  std::vector<Refined> coarse;
  for (const Hypothesis& h : hypotheses) {
    const Rigid3d guess(Eigen::Quaterniond(Yaw(h.yaw)) * level_from_scan, h.t);
    coarse.push_back({guess, Fitness(index_->vgicp, vgicp_points, guess, o.coarse_fitness_distance), &h});
  }
  std::stable_sort(coarse.begin(), coarse.end(), [](const Refined& a, const Refined& b) { return a.fitness > b.fitness; });
  if (coarse.size() > static_cast<std::size_t>(o.hypotheses)) coarse.resize(o.hypotheses);
  std::vector<Refined> refined;
  for (const Refined& c : coarse) {
    const Hypothesis& h = *c.from;
    const VgicpResult r = Register(index_->vgicp, vgicp_points, c.pose);
    refined.push_back({r.target_from_source, Fitness(index_->vgicp, vgicp_points, r.target_from_source, o.fitness_distance),
                       &h});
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
  result.votes = best.from->votes;
  result.inliers = best.from->score;
  if (best.fitness < o.min_fitness) {
    return finish(fmt::format("fitness {:.3f} below min_fitness {:.3f}", best.fitness, o.min_fitness));
  }
  if (best.fitness - result.second_fitness < o.min_fitness_margin) {
    return finish(fmt::format("ambiguous: a distinct pose fits {:.3f} against the best {:.3f}", result.second_fitness,
                              best.fitness));
  }
  result.accepted = true;
  return finish("accepted");
}

}  // namespace mavis
