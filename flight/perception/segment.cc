#include "flight/perception/segment.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <numeric>
#include <map>
#include <random>
#include <set>

#include <Eigen/Dense>
#include <pcl/common/io.h>
#include <pcl/console/print.h>
#include <pcl/features/normal_3d_omp.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>
#include <pcl/segmentation/sac_segmentation.h>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/parallel.h"
#include "core/stats.h"
#include "core/voxel.h"

namespace mavis {

void SegmentOptions::Check() const {
  csf.Check();
  auto positive = [](double v, const char* name) {
    MAVIS_CHECK_INPUT(v > 0.0 && std::isfinite(v), "segment.{} must be > 0, got {}", name, v);
  };
  positive(voxel_size, "voxel_size");
  positive(min_room_height, "min_room_height");
  positive(plane_distance, "plane_distance");
  positive(surface_band, "surface_band");
  MAVIS_CHECK_INPUT(roof_band >= 0.0 && std::isfinite(roof_band), "segment.roof_band must be finite and >= 0, got {}",
                    roof_band);
  positive(wall_min_length, "wall_min_length");
  positive(wall_min_height, "wall_min_height");
  positive(wall_gap, "wall_gap");
  positive(wall_max_thickness, "wall_max_thickness");
  positive(wall_sample_radius, "wall_sample_radius");
  positive(wall_occluder_distance, "wall_occluder_distance");
  MAVIS_CHECK_INPUT(wall_min_fill >= 0.0 && wall_min_fill <= 1.0, "segment.wall_min_fill must be in [0, 1], got {}",
                    wall_min_fill);
  positive(cluster_tolerance, "cluster_tolerance");
  positive(column_max_width, "column_max_width");
  positive(column_cell, "column_cell");
  positive(column_slice, "column_slice");
  auto angle = [](double v, const char* name) {
    MAVIS_CHECK_INPUT(v > 0.0 && v < 90.0, "segment.{} must be in (0, 90) degrees, got {}", name, v);
  };
  angle(surface_max_angle_deg, "surface_max_angle_deg");
  angle(roof_max_angle_deg, "roof_max_angle_deg");
  angle(wall_normal_angle_deg, "wall_normal_angle_deg");
  angle(wall_max_tilt_deg, "wall_max_tilt_deg");
  angle(column_max_tilt_deg, "column_max_tilt_deg");
  MAVIS_CHECK_INPUT(normal_neighbours >= 3 && normal_neighbours <= 200,
                    "segment.normal_neighbours must be in [3, 200], got {}", normal_neighbours);
  MAVIS_CHECK_INPUT(normal_distance_weight >= 0.0 && normal_distance_weight <= 1.0,
                    "segment.normal_distance_weight must be in [0, 1], got {}", normal_distance_weight);
  MAVIS_CHECK_INPUT(ransac_iterations >= 1, "segment.ransac_iterations must be >= 1, got {}", ransac_iterations);
  MAVIS_CHECK_INPUT(ransac_sample >= 100, "segment.ransac_sample must be >= 100, got {}", ransac_sample);
  MAVIS_CHECK_INPUT(max_planes >= 0, "segment.max_planes must be >= 0, got {}", max_planes);
  MAVIS_CHECK_INPUT(cluster_min_points >= 1, "segment.cluster_min_points must be >= 1, got {}", cluster_min_points);
  MAVIS_CHECK_INPUT(column_min_height_ratio > 0.0 && column_min_height_ratio <= 1.0,
                    "segment.column_min_height_ratio must be in (0, 1], got {}", column_min_height_ratio);
}

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }
double Cos(double deg) { return std::cos(deg * std::numbers::pi / 180.0); }
double Sin(double deg) { return std::sin(deg * std::numbers::pi / 180.0); }

enum VoxelState : std::uint8_t { kFree = 0, kWall = 1, kNotWall = 2, kColumn = 3 };

// The map at working resolution: one centroid per occupied voxel of the points that are
// neither ground nor roof, each point knowing its voxel.
struct Voxels {
  std::vector<Eigen::Vector3f> centre;
  std::vector<Eigen::Vector3f> normal;  // NaN where too few neighbours
  std::vector<std::int32_t> of_point;   // -1 for points in no voxel
  std::vector<std::int64_t> count;
};

Voxels Voxelize(const std::vector<Eigen::Vector3f>& points, const std::vector<std::uint8_t>& use, double size) {
  Voxels v;
  v.of_point.assign(points.size(), -1);
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity());
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (use[i]) lo = lo.cwiseMin(points[i]);
  }
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keys;
  keys.reserve(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!use[i]) continue;
    const Eigen::Vector3f c = ((points[i] - lo) / static_cast<float>(size)).array().floor();
    // Non-negative from `lo`, clamped to the key's 21 bits (so the bias is taken off again).
    const auto k = [](float x) { return static_cast<std::int64_t>(std::clamp(x, 0.0f, 2097151.0f)) - kVoxelKeyBias; };
    keys.emplace_back(VoxelKey(k(c.x()), k(c.y()), k(c.z())), static_cast<std::uint32_t>(i));
  }
  std::sort(keys.begin(), keys.end());
  for (std::size_t a = 0; a < keys.size();) {
    std::size_t b = a;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    const auto id = static_cast<std::int32_t>(v.centre.size());
    for (; b < keys.size() && keys[b].first == keys[a].first; ++b) {
      sum += points[keys[b].second].cast<double>();
      v.of_point[keys[b].second] = id;
    }
    v.centre.push_back((sum / static_cast<double>(b - a)).cast<float>());
    v.count.push_back(static_cast<std::int64_t>(b - a));
    a = b;
  }
  return v;
}

pcl::PointCloud<pcl::PointXYZ>::Ptr ToPcl(const std::vector<Eigen::Vector3f>& points,
                                          const std::vector<int>* subset = nullptr) {
  auto cloud = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  const std::size_t n = subset ? subset->size() : points.size();
  cloud->resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto& p = points[subset ? (*subset)[i] : i];
    (*cloud)[i] = pcl::PointXYZ(p.x(), p.y(), p.z());
  }
  return cloud;
}

std::vector<Eigen::Vector3f> EstimateNormals(const std::vector<Eigen::Vector3f>& centres, int k) {
  std::vector<Eigen::Vector3f> out(centres.size(), Eigen::Vector3f::Constant(std::nanf("")));
  if (centres.size() < 3) return out;
  auto cloud = ToPcl(centres);
  pcl::NormalEstimationOMP<pcl::PointXYZ, pcl::Normal> ne(NumThreads());
  ne.setInputCloud(cloud);
  ne.setSearchMethod(std::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
  ne.setKSearch(std::min<int>(k, static_cast<int>(centres.size())));
  pcl::PointCloud<pcl::Normal> normals;
  ne.compute(normals);
  for (std::size_t i = 0; i < centres.size(); ++i) out[i] = normals[i].getNormalVector3fMap();
  return out;
}

// Least-squares plane through points (unit normal n, offset d: n.p + d = 0).
Eigen::Vector4d FitPlane(const std::vector<Eigen::Vector3f>& points, const std::vector<int>& idx) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int i : idx) mean += points[i].cast<double>();
  mean /= static_cast<double>(idx.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (int i : idx) {
    const Eigen::Vector3d d = points[i].cast<double>() - mean;
    cov += d * d.transpose();
  }
  const Eigen::Vector3d n = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov).eigenvectors().col(0);
  return {n.x(), n.y(), n.z(), -n.dot(mean)};
}

// RANSAC plane (PCL) on up to `sample` of the given points; empty when it finds none.
std::vector<int> RansacPlane(const std::vector<Eigen::Vector3f>& points, std::vector<int> idx, double distance,
                             int sample, int iterations, std::mt19937& rng, Eigen::Vector4d* plane) {
  if (idx.size() < 3) return {};
  if (idx.size() > static_cast<std::size_t>(sample)) {
    std::shuffle(idx.begin(), idx.end(), rng);
    idx.resize(sample);
  }
  auto cloud = ToPcl(points, &idx);
  pcl::SACSegmentation<pcl::PointXYZ> seg;
  seg.setModelType(pcl::SACMODEL_PLANE);
  seg.setMethodType(pcl::SAC_RANSAC);
  seg.setDistanceThreshold(distance);
  seg.setMaxIterations(iterations);
  seg.setOptimizeCoefficients(true);
  seg.setInputCloud(cloud);
  pcl::PointIndices inliers;
  pcl::ModelCoefficients coefficients;
  seg.segment(inliers, coefficients);
  if (inliers.indices.size() < 3 || coefficients.values.size() != 4) return {};
  *plane = Eigen::Vector4d(coefficients.values[0], coefficients.values[1], coefficients.values[2],
                           coefficients.values[3]);
  *plane /= plane->head<3>().norm();
  std::vector<int> out;
  for (int i : inliers.indices) out.push_back(idx[i]);
  return out;
}

// Union-find over cell indices.
struct Dsu {
  std::vector<int> parent;
  explicit Dsu(int n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int Find(int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  void Join(int a, int b) { parent[Find(a)] = Find(b); }
};

// Groups 2-D points into components of cells of `cell` side, cells within `reach` cells joined.
std::vector<int> GridComponents(const std::vector<Eigen::Vector2d>& xy, double cell, int reach, int* count) {
  *count = 0;
  if (xy.empty()) return {};
  Eigen::Vector2d lo = xy[0], hi = xy[0];
  for (const auto& p : xy) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const int w = static_cast<int>((hi.x() - lo.x()) / cell) + 1, h = static_cast<int>((hi.y() - lo.y()) / cell) + 1;
  std::vector<int> cell_of(xy.size());
  std::vector<int> occupied(static_cast<std::size_t>(w) * h, -1);
  for (std::size_t i = 0; i < xy.size(); ++i) {
    const int cx = std::min(w - 1, static_cast<int>((xy[i].x() - lo.x()) / cell));
    const int cy = std::min(h - 1, static_cast<int>((xy[i].y() - lo.y()) / cell));
    cell_of[i] = cy * w + cx;
    occupied[cell_of[i]] = 1;
  }
  Dsu dsu(w * h);
  for (int cy = 0; cy < h; ++cy) {
    for (int cx = 0; cx < w; ++cx) {
      if (occupied[cy * w + cx] < 0) continue;
      for (int dy = 0; dy <= reach; ++dy) {
        for (int dx = -reach; dx <= reach; ++dx) {
          if (dy == 0 && dx <= 0) continue;
          const int nx = cx + dx, ny = cy + dy;
          if (nx < 0 || nx >= w || ny >= h || occupied[ny * w + nx] < 0) continue;
          dsu.Join(cy * w + cx, ny * w + nx);
        }
      }
    }
  }
  std::vector<int> label(static_cast<std::size_t>(w) * h, -1), out(xy.size());
  for (std::size_t i = 0; i < xy.size(); ++i) {
    const int root = dsu.Find(cell_of[i]);
    if (label[root] < 0) label[root] = (*count)++;
    out[i] = label[root];
  }
  return out;
}

struct Wall {
  Eigen::Vector4d plane;        // unit normal, offset
  std::vector<int> voxels;
  double s_min, s_max, z_min, z_max;  // extent along the wall (s) and in height
  double d_min, d_max;                // signed distances to the plane (both faces of a wall)
  bool two_faces = false;             // two faces with the room on both sides (else one face, perhaps seen twice)
  double face_lo = 0, face_hi = 0;    // signed distances of the faces (medians either side of the middle)
};

Eigen::Vector3d AlongWall(const Eigen::Vector3d& n) {
  const Eigen::Vector3d u = Eigen::Vector3d::UnitZ().cross(n);
  return u.norm() > 1e-9 ? u.normalized() : Eigen::Vector3d::UnitX();
}

void UpdateExtent(const std::vector<Eigen::Vector3f>& centre, Wall* wall) {
  const Eigen::Vector3d u = AlongWall(wall->plane.head<3>());
  wall->s_min = wall->z_min = wall->d_min = std::numeric_limits<double>::infinity();
  wall->s_max = wall->z_max = wall->d_max = -std::numeric_limits<double>::infinity();
  for (int v : wall->voxels) {
    const double s = u.dot(centre[v].cast<double>());
    const double d = wall->plane.head<3>().dot(centre[v].cast<double>()) + wall->plane(3);
    wall->d_min = std::min(wall->d_min, d), wall->d_max = std::max(wall->d_max, d);
    wall->s_min = std::min(wall->s_min, s), wall->s_max = std::max(wall->s_max, s);
    wall->z_min = std::min(wall->z_min, double(centre[v].z()));
    wall->z_max = std::max(wall->z_max, double(centre[v].z()));
  }
  // The faces: extremes are noise, absorbed corners, pipes and survey drift; medians are not.
  const double mid = 0.5 * (wall->d_min + wall->d_max);
  std::vector<double> lo, hi;
  for (int v : wall->voxels) {
    const double d = wall->plane.head<3>().dot(centre[v].cast<double>()) + wall->plane(3);
    (!wall->two_faces || d < mid ? lo : hi).push_back(d);
  }
  wall->face_lo = lo.empty() ? mid : Quantile(lo, 0.5);
  wall->face_hi = hi.empty() ? wall->face_lo : Quantile(hi, 0.5);
}

// Distance of a point at signed distance `d` from the wall's plane to the nearest face: one of
// the two faces, or the plane when a single face was seen (the spread around it is noise).
double FaceDistance(const Wall& w, double d) {
  if (!w.two_faces) return std::abs(d);
  return std::min(std::abs(d - w.face_lo), std::abs(d - w.face_hi));
}

class Segmenter {
 public:
  Segmenter(const SegmentOptions& options, const std::vector<Eigen::Vector3f>& points)
      : o_(options), points_(points), rng_(1) {}

  Segmentation Run();

 private:
  void GroundAndRoof();
  void FindWalls();
  void MergeWalls();
  void AbsorbIntoWalls();
  void FindColumns(bool split);
  bool InWallSlab(const std::vector<int>& voxels, const Eigen::Vector3d& mean) const;
  bool ColumnFromVoxels(const std::vector<int>& voxels);
  std::vector<std::vector<int>> Clusters(const std::vector<int>& voxels) const;
  std::vector<std::vector<int>> SplitByVerticalOccupancy(const std::vector<int>& voxels) const;
  double FloorZ(double x, double y) const { return ground_found_ ? ground_.SurfaceZAt(x, y) : z_lo_; }
  double RoofZ(double x, double y) const { return roof_found_ ? roof_.SurfaceZAt(x, y) : z_hi_; }
  void Risers(int ground_id);
  void Finish();

  const SegmentOptions& o_;
  const std::vector<Eigen::Vector3f>& points_;
  std::mt19937 rng_;
  Segmentation out_;
  std::vector<std::uint8_t> finite_;
  CsfResult ground_, roof_;
  bool ground_found_ = false, roof_found_ = false;
  double z_lo_ = 0.0, z_hi_ = 0.0;
  Eigen::Vector3d centroid_ = Eigen::Vector3d::Zero();
  Voxels vox_;
  std::vector<std::uint8_t> state_;
  std::vector<std::uint8_t> in_roof_band_;  // per voxel: within roof_band below the roof
  // Floor seen from above, on a 2D grid: both sides of a wall with two faces are in the room.
  struct FloorGrid {
    Eigen::Vector2d origin = Eigen::Vector2d::Zero();
    double cell = 0.3;
    int cols = 0, rows = 0;
    std::vector<std::uint8_t> seen;  // a ground point in the cell (BuildFloorGrid)
    bool empty() const { return cols == 0; }
    bool At(const Eigen::Vector2d& p) const {
      const int c = static_cast<int>(std::floor((p.x() - origin.x()) / cell)), r = static_cast<int>(std::floor((p.y() - origin.y()) / cell));
      return c >= 0 && r >= 0 && c < cols && r < rows && seen[static_cast<std::size_t>(r) * cols + c];
    }
  } floor_grid_;
  // A grid over the ground points' extent (cells of 2 voxels, or coarser so that it holds at
  // most 1e7 cells: bounded by the data, not by a stray point); empty without ground.
  FloorGrid GroundGrid() const;
  void BuildFloorGrid();
  void RefitFace(Wall* w) const;
  // Whether the room's floor lies on both sides of the slab [d0, d1] of plane `a` over [s0, s1].
  bool FloorOnBothSides(const Eigen::Vector4d& a, double s0, double s1, double d0, double d1) const;
  std::vector<Wall> walls_;
  struct Column {
    std::vector<int> voxels;
    ColumnSection section;
    SiteInstance instance;
    Eigen::Vector3d axis;
  };
  std::vector<Column> columns_;
};

void Segmenter::GroundAndRoof() {
  const std::size_t n = points_.size();
  auto t = Clock::now();
  Voxels full = Voxelize(points_, finite_, o_.voxel_size);
  full.normal = EstimateNormals(full.centre, o_.normal_neighbours);
  out_.timings["normals"] = Since(t);
  t = Clock::now();
  ground_ = RunCsf(o_.csf, points_, true);
  roof_ = RunCsf(o_.csf, points_, false);
  out_.timings["csf"] = Since(t);

  // CSF keeps everything within class_threshold of the cloth, which includes the bottom of
  // walls, columns and clutter tops (pallets): surfaces are the points close to the cloth
  // on voxels whose normal is along the ground normal.
  const double cos_surface = Cos(o_.surface_max_angle_deg);
  const std::size_t nv = full.centre.size();
  auto flat = [&](int v, const Eigen::Vector3d& up) {
    return full.normal[v].allFinite() && std::abs(full.normal[v].cast<double>().dot(up)) >= cos_surface;
  };
  auto majority = [&](const std::vector<std::uint8_t>& point_flag, const Eigen::Vector3d& up) {
    std::vector<std::int64_t> votes(nv, 0);
    for (std::size_t i = 0; i < n; ++i) votes[full.of_point[i] >= 0 ? full.of_point[i] : 0] += point_flag[i];
    std::vector<int> out;
    for (std::size_t v = 0; v < nv; ++v) {
      if (2 * votes[v] > full.count[v] && flat(static_cast<int>(v), up)) out.push_back(static_cast<int>(v));
    }
    return out;
  };
  std::vector<std::uint8_t> near(n, 0);
  for (std::size_t i = 0; i < n; ++i) near[i] = finite_[i] && ground_.surface[i] && ground_.distance[i] < o_.surface_band;
  Eigen::Vector4d plane;
  if (!RansacPlane(full.centre, majority(near, Eigen::Vector3d::UnitZ()), 2 * o_.plane_distance, o_.ransac_sample,
                   o_.ransac_iterations, rng_, &plane).empty()) {
    out_.ground_normal = plane.head<3>();
    if (out_.ground_normal.z() < 0) out_.ground_normal = -out_.ground_normal;
    ground_found_ = true;
  }
  const Eigen::Vector3d up = out_.ground_normal;
  out_.ground_found = ground_found_;
  for (std::size_t i = 0; i < n; ++i) {
    if (ground_found_ && near[i] && flat(full.of_point[i], up)) out_.label[i] = static_cast<std::uint8_t>(Label::kGround);
  }

  // Raised levels the cloth cannot see from below when the floor under them is in the map
  // (a loading dock, a ramp, a mezzanine over a visible floor): the cloth dropped again on
  // what is not ground, kept where it lands on large, flat, connected areas.
  if (ground_found_ && o_.csf.min_level_area > 0) {
    std::vector<Eigen::Vector3f> upper(points_);
    for (std::size_t i = 0; i < n; ++i) {
      if (out_.label[i] != 0) upper[i] = Eigen::Vector3f::Constant(std::numeric_limits<float>::quiet_NaN());
    }
    const CsfResult level = RunCsf(o_.csf, upper, true);
    const double cell = o_.csf.cloth_resolution;
    const Eigen::Vector2d origin = level.cloth.origin();
    const int cols = level.cloth.cols(), rows = level.cloth.rows();
    std::vector<std::int32_t> hits(static_cast<std::size_t>(std::max(cols, 1)) * std::max(rows, 1), 0);
    auto cell_of = [&](std::size_t i) {
      const int c = std::clamp(static_cast<int>((points_[i].x() - origin.x()) / cell), 0, cols - 1);
      const int r = std::clamp(static_cast<int>((points_[i].y() - origin.y()) / cell), 0, rows - 1);
      return r * cols + c;
    };
    std::vector<std::uint8_t> candidate(n, 0);
    for (std::size_t i = 0; i < n && cols > 0; ++i) {
      if (!upper[i].allFinite() || !level.surface[i] || level.distance[i] >= o_.surface_band ||
          !flat(full.of_point[i], up) ||
          roof_.SurfaceZAt(points_[i].x(), points_[i].y()) - points_[i].z() < o_.min_room_height) {
        continue;
      }
      candidate[i] = 1;
      ++hits[cell_of(i)];
    }
    // Cells well covered by candidates, grouped; a level is large and more than a strip wide.
    const double expected = static_cast<double>(n) / std::max(1.0, static_cast<double>(cols) * rows);
    std::vector<std::uint8_t> covered(hits.size(), 0);
    for (std::size_t c = 0; c < hits.size(); ++c) covered[c] = hits[c] >= std::max(3.0, 0.1 * expected);
    std::vector<Eigen::Vector2d> cells;
    std::vector<int> cell_index;
    for (int c = 0; c < static_cast<int>(covered.size()); ++c) {
      if (covered[c]) cells.emplace_back(c % cols, c / cols), cell_index.push_back(c);
    }
    int groups = 0;
    const std::vector<int> group = GridComponents(cells, 1.0, 1, &groups);
    std::vector<int> interior(groups, 0);
    for (std::size_t k = 0; k < cells.size(); ++k) {
      const int c = cell_index[k], x = c % cols, y = c / cols;
      const bool inner = x > 0 && y > 0 && x + 1 < cols && y + 1 < rows && covered[c - 1] && covered[c + 1] &&
                         covered[c - cols] && covered[c + cols];
      interior[group[k]] += inner;
    }
    std::vector<std::int32_t> keep(hits.size(), 0);
    for (std::size_t k = 0; k < cells.size(); ++k) {
      keep[cell_index[k]] = interior[group[k]] * cell * cell >= 0.5 * o_.csf.min_level_area;
    }
    for (std::size_t i = 0; i < n; ++i) {
      if (candidate[i] && keep[cell_of(i)]) out_.label[i] = static_cast<std::uint8_t>(Label::kGround);
    }
  }

  // Roof: CSF on the flipped cloud, flat and well above the floor; its RANSAC plane normal
  // (pointing into the room) must be opposite the ground normal.
  for (std::size_t i = 0; i < n; ++i) {
    near[i] = finite_[i] && out_.label[i] == 0 && roof_.surface[i] && roof_.distance[i] < o_.surface_band &&
              points_[i].z() - FloorZ(points_[i].x(), points_[i].y()) >= o_.min_room_height &&
              flat(full.of_point[i], up);
  }
  if (!RansacPlane(full.centre, majority(near, up), 2 * o_.plane_distance, o_.ransac_sample, o_.ransac_iterations,
                   rng_, &plane).empty()) {
    Eigen::Vector3d nr = plane.head<3>();
    if (nr.dot(centroid_) + plane(3) < 0) nr = -nr;  // into the room: towards the map's centroid
    out_.roof_normal = nr;
    roof_found_ = nr.dot(up) <= -Cos(o_.roof_max_angle_deg);
  }
  out_.roof_found = roof_found_;
  for (std::size_t i = 0; i < n; ++i) {
    if (roof_found_ && near[i]) out_.label[i] = static_cast<std::uint8_t>(Label::kRoof);
  }

  // The rest goes on at working resolution: centroids of its points in the same voxels,
  // with the normals of the full map.
  std::vector<std::int32_t> rest_id(nv, -1);
  std::vector<Eigen::Vector3d> sum;
  vox_.of_point.assign(n, -1);
  for (std::size_t i = 0; i < n; ++i) {
    if (!finite_[i] || out_.label[i] != 0) continue;
    std::int32_t& r = rest_id[full.of_point[i]];
    if (r < 0) {
      r = static_cast<std::int32_t>(sum.size());
      sum.emplace_back(Eigen::Vector3d::Zero());
      vox_.count.push_back(0);
      vox_.normal.push_back(full.normal[full.of_point[i]]);
    }
    sum[r] += points_[i].cast<double>();
    ++vox_.count[r];
    vox_.of_point[i] = r;
  }
  vox_.centre.resize(sum.size());
  for (std::size_t r = 0; r < sum.size(); ++r) vox_.centre[r] = (sum[r] / static_cast<double>(vox_.count[r])).cast<float>();
  state_.assign(vox_.centre.size(), kFree);
  in_roof_band_.assign(vox_.centre.size(), 0);
  if (roof_found_) {
    for (std::size_t r = 0; r < sum.size(); ++r) {
      const Eigen::Vector3f& c = vox_.centre[r];
      in_roof_band_[r] = RoofZ(c.x(), c.y()) - c.z() < o_.roof_band;
    }
  }
}

std::vector<std::vector<int>> Segmenter::Clusters(const std::vector<int>& voxels) const {
  std::vector<std::vector<int>> out;
  if (voxels.size() < static_cast<std::size_t>(o_.cluster_min_points)) return out;
  auto cloud = ToPcl(vox_.centre, &voxels);
  auto tree = std::make_shared<pcl::search::KdTree<pcl::PointXYZ>>();
  tree->setInputCloud(cloud);
  pcl::EuclideanClusterExtraction<pcl::PointXYZ> ec;
  ec.setClusterTolerance(o_.cluster_tolerance);
  ec.setMinClusterSize(o_.cluster_min_points);
  ec.setMaxClusterSize(std::numeric_limits<int>::max());
  ec.setSearchMethod(tree);
  ec.setInputCloud(cloud);
  std::vector<pcl::PointIndices> clusters;
  ec.extract(clusters);
  for (const auto& c : clusters) {
    std::vector<int> ids;
    for (int i : c.indices) ids.push_back(voxels[i]);
    out.push_back(std::move(ids));
  }
  return out;
}

bool Segmenter::ColumnFromVoxels(const std::vector<int>& voxels) {
  if (voxels.size() < static_cast<std::size_t>(o_.cluster_min_points)) return false;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  double z_min = std::numeric_limits<double>::infinity(), z_max = -z_min;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(z_min), hi = -lo;
  for (int v : voxels) {
    const Eigen::Vector3d p = vox_.centre[v].cast<double>();
    mean += p, lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  }
  mean /= static_cast<double>(voxels.size());
  z_min = lo.z(), z_max = hi.z();
  // Cheap rejections first: a footprint much larger than a column.
  const double diagonal_limit = std::sqrt(2.0) * o_.column_max_width + 2 * o_.voxel_size;
  if ((hi - lo).head<2>().norm() > diagonal_limit) return false;
  const double floor_z = FloorZ(mean.x(), mean.y()), roof_z = RoofZ(mean.x(), mean.y());
  const double span = roof_z - floor_z;
  // Clusters leave out the band under the roof: the ratio is of the height they can reach
  // (in a 4 m hall a floor-to-roof column reaches only 79 % of the span below a 0.85 m band).
  const double reach = span - (roof_found_ ? std::min(o_.roof_band, 0.5 * span) : 0.0);
  if (span < o_.min_room_height || z_max - z_min < o_.column_min_height_ratio * reach) return false;
  if (InWallSlab(voxels, mean)) return false;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (int v : voxels) {
    const Eigen::Vector3d d = vox_.centre[v].cast<double>() - mean;
    cov += d * d.transpose();
  }
  Eigen::Vector3d axis = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov).eigenvectors().col(2);
  if (axis.z() < 0) axis = -axis;
  if (axis.z() < Cos(o_.column_max_tilt_deg)) return false;
  std::vector<Eigen::Vector2d> xy;
  xy.reserve(voxels.size());
  for (int v : voxels) xy.push_back(vox_.centre[v].head<2>().cast<double>());
  const ColumnSection s = FitColumnSection(xy);
  const double big = std::max(s.width, s.depth), small = std::min(s.width, s.depth);
  if (big > o_.column_max_width || small < o_.voxel_size || big > 4.0 * small) return false;

  Column c;
  c.voxels = voxels;
  c.section = s;
  c.axis = axis;
  SiteInstance& in = c.instance;
  in.label = Label::kColumn;
  in.round = s.round;
  in.centre = Eigen::Vector3d(s.centre.x(), s.centre.y(), FloorZ(s.centre.x(), s.centre.y()));
  in.normal = axis;
  in.yaw = s.yaw;
  // The band under the roof was left out of clustering: a column reaching it reaches the roof.
  const double top = roof_found_ && roof_z - z_max < o_.roof_band + o_.voxel_size ? roof_z : z_max;
  in.size = Eigen::Vector3d(s.width, s.depth, top - in.centre.z());
  columns_.push_back(std::move(c));
  for (int v : voxels) state_[v] = kColumn;
  return true;
}

bool Segmenter::InWallSlab(const std::vector<int>& voxels, const Eigen::Vector3d& p) const {
  // The end of a free-standing wall and the jambs of its openings are narrow vertical faces
  // inside the wall's slab, square to it (so not absorbed into it): not columns. A pilaster
  // stands in front of the face, on the room's side. Of a wall seen from one side only, the
  // room is where the floor is: behind the face are its thickness and door reveals.
  const double front = 0.5 * o_.voxel_size, back = o_.wall_max_thickness;
  for (const Wall& w : walls_) {
    const Eigen::Vector3d n = w.plane.head<3>();
    const double d = n.dot(p) + w.plane(3), s = AlongWall(n).dot(p);
    if (s < w.s_min - 2 * o_.voxel_size || s > w.s_max + 2 * o_.voxel_size) continue;
    double below = front, above = front;  // margins beyond face_lo and face_hi
    if (!w.two_faces) {
      const Eigen::Vector3d on = p - n * (d - w.face_lo);
      const double reach = back + floor_grid_.cell;
      const bool floor_above = floor_grid_.At((on + n * reach).head<2>()), floor_below = floor_grid_.At((on - n * reach).head<2>());
      below = floor_below && !floor_above ? front : back;
      above = floor_above && !floor_below ? front : back;
    }
    if (d >= w.face_lo - below && d <= w.face_hi + above) return true;
    // Or most of it lies between the faces (a wall's end, its cluster's centre pulled outside
    // by the corners); a pilaster stands out of the face by its depth.
    if (w.two_faces) {
      std::size_t inside = 0;
      for (int v : voxels) {
        const double dv = n.dot(vox_.centre[v].cast<double>()) + w.plane(3);
        inside += dv >= w.face_lo - o_.voxel_size && dv <= w.face_hi + o_.voxel_size;
      }
      if (static_cast<double>(inside) >= 0.7 * static_cast<double>(voxels.size())) return true;
    }
  }
  return false;
}

std::vector<std::vector<int>> Segmenter::SplitByVerticalOccupancy(const std::vector<int>& voxels) const {
  // Cells of the floor grid that are occupied over most of the floor-to-roof height are
  // vertical structure; clutter and low objects touching a column are not.
  std::vector<Eigen::Vector2d> xy;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int v : voxels) {
    xy.push_back(vox_.centre[v].head<2>().cast<double>());
    mean += vox_.centre[v].cast<double>();
  }
  mean /= static_cast<double>(voxels.size());
  Eigen::Vector2d lo = xy[0], hi = xy[0];
  for (const auto& p : xy) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const double cell = std::max(o_.column_cell, o_.voxel_size);  // no gaps between voxel centroids
  const int w = static_cast<int>((hi.x() - lo.x()) / cell) + 1, h = static_cast<int>((hi.y() - lo.y()) / cell) + 1;
  if (static_cast<double>(w) * h > 4e7) return {};
  const double floor_z = FloorZ(mean.x(), mean.y()), span = RoofZ(mean.x(), mean.y()) - floor_z;
  if (span < o_.min_room_height) return {};
  const double slice = std::max(o_.column_slice, span / 64.0);
  const int slices = std::max(1, static_cast<int>(span / slice));
  std::vector<std::uint64_t> bits(static_cast<std::size_t>(w) * h, 0);
  std::vector<int> cell_of(voxels.size());
  for (std::size_t i = 0; i < voxels.size(); ++i) {
    const int cx = std::min(w - 1, static_cast<int>((xy[i].x() - lo.x()) / cell));
    const int cy = std::min(h - 1, static_cast<int>((xy[i].y() - lo.y()) / cell));
    cell_of[i] = cy * w + cx;
    const int k = static_cast<int>((vox_.centre[voxels[i]].z() - floor_z) / slice);
    if (k >= 0 && k < 64) bits[cell_of[i]] |= std::uint64_t{1} << k;
  }
  const int need = static_cast<int>(std::ceil(o_.column_min_height_ratio * slices));
  std::vector<Eigen::Vector2d> tall;
  std::vector<int> tall_cell;
  for (int c = 0; c < w * h; ++c) {
    if (std::popcount(bits[c]) >= need) {
      tall.emplace_back(c % w, c / w);
      tall_cell.push_back(c);
    }
  }
  int count = 0;
  const std::vector<int> component = GridComponents(tall, 1.0, 2, &count);
  // Each tall component takes the cluster's voxels in its cells and their 8 neighbours.
  std::vector<int> owner(static_cast<std::size_t>(w) * h, -1);
  for (std::size_t t = 0; t < tall.size(); ++t) {
    const int cx = tall_cell[t] % w, cy = tall_cell[t] / w;
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const int nx = cx + dx, ny = cy + dy;
        if (nx >= 0 && nx < w && ny >= 0 && ny < h && owner[ny * w + nx] < 0) owner[ny * w + nx] = component[t];
      }
    }
  }
  std::vector<std::vector<int>> out(count);
  for (std::size_t i = 0; i < voxels.size(); ++i) {
    if (owner[cell_of[i]] >= 0) out[owner[cell_of[i]]].push_back(voxels[i]);
  }
  return out;
}

void Segmenter::FindColumns(bool split) {
  // Without the band under the roof, so beams do not tie columns together.
  std::vector<int> free;
  for (std::size_t v = 0; v < state_.size(); ++v) {
    if ((state_[v] == kFree || state_[v] == kNotWall) && !in_roof_band_[v]) free.push_back(static_cast<int>(v));
  }
  const std::size_t before = columns_.size();
  for (const auto& cluster : Clusters(free)) {
    if (ColumnFromVoxels(cluster) || !split) continue;
    for (const auto& part : SplitByVerticalOccupancy(cluster)) ColumnFromVoxels(part);
  }
  // Each new column takes the band voxels on its outline (not beams crossing over it).
  for (std::size_t k = before; k < columns_.size(); ++k) {
    Column& c = columns_[k];
    const ColumnSection& s = c.section;
    const Eigen::Vector2d u(std::cos(s.yaw), std::sin(s.yaw)), w(-std::sin(s.yaw), std::cos(s.yaw));
    // Only faces (horizontal normals) on the outline: the beams crossing over the column are
    // flat underneath and their sides lie inside the column's outline.
    const double near = o_.voxel_size;  // the outline of a survey map's column is a voxel thick (drift)
    for (std::size_t v = 0; v < state_.size(); ++v) {
      if (!in_roof_band_[v] || state_[v] == kColumn || state_[v] == kWall) continue;
      if (!vox_.normal[v].allFinite() || std::abs(vox_.normal[v].z()) > 0.5) continue;
      const Eigen::Vector2d d = vox_.centre[v].head<2>().cast<double>() - s.centre;
      double off;
      if (s.round) {
        off = std::abs(d.norm() - 0.5 * s.width);
      } else {
        const Eigen::Vector2d q(std::abs(d.dot(u)) - 0.5 * s.width, std::abs(d.dot(w)) - 0.5 * s.depth);
        off = q.maxCoeff() > 0 ? q.cwiseMax(0.0).norm() : -q.maxCoeff();
      }
      if (off < near) {
        c.voxels.push_back(static_cast<int>(v));
        state_[v] = kColumn;
      }
    }
  }
}

void Segmenter::FindWalls() {
  const double sin_horizontal = Sin(90.0 - o_.surface_max_angle_deg);
  const double cos_agree = Cos(o_.wall_normal_angle_deg);
  const double min_inliers = 0.5 * o_.wall_min_length * o_.wall_min_height / (o_.voxel_size * o_.voxel_size);
  int round = 0;
  for (; round < o_.max_planes; ++round) {
    std::vector<int> pool;
    for (std::size_t v = 0; v < state_.size(); ++v) {
      const Eigen::Vector3f& n = vox_.normal[v];
      if (state_[v] == kFree && n.allFinite() && std::abs(n.z()) < sin_horizontal) pool.push_back(static_cast<int>(v));
    }
    if (static_cast<double>(pool.size()) < min_inliers) break;
    std::vector<int> sample = pool;
    if (sample.size() > static_cast<std::size_t>(o_.ransac_sample)) {
      std::shuffle(sample.begin(), sample.end(), rng_);
      sample.resize(o_.ransac_sample);
    }
    auto cloud = ToPcl(vox_.centre, &sample);
    auto normals = std::make_shared<pcl::PointCloud<pcl::Normal>>();
    normals->resize(sample.size());
    for (std::size_t i = 0; i < sample.size(); ++i) {
      const Eigen::Vector3f& n = vox_.normal[sample[i]];
      (*normals)[i] = pcl::Normal(n.x(), n.y(), n.z());
    }
    auto tree = std::make_shared<pcl::search::KdTree<pcl::PointXYZ>>();
    tree->setInputCloud(cloud);
    pcl::SACSegmentationFromNormals<pcl::PointXYZ, pcl::Normal> seg;
    seg.setModelType(pcl::SACMODEL_NORMAL_PLANE);
    seg.setMethodType(pcl::SAC_RANSAC);
    seg.setNormalDistanceWeight(o_.normal_distance_weight);
    seg.setDistanceThreshold(o_.plane_distance);
    seg.setMaxIterations(o_.ransac_iterations);
    seg.setSamplesMaxDist(o_.wall_sample_radius, tree);
    seg.setOptimizeCoefficients(true);
    seg.setInputCloud(cloud);
    seg.setInputNormals(normals);
    pcl::PointIndices sac_inliers;
    pcl::ModelCoefficients coefficients;
    seg.segment(sac_inliers, coefficients);
    if (sac_inliers.indices.size() < 3 || coefficients.values.size() != 4) break;
    Eigen::Vector4d plane(coefficients.values[0], coefficients.values[1], coefficients.values[2],
                          coefficients.values[3]);
    plane /= plane.head<3>().norm();

    // Inliers in the whole pool by distance and normal agreement, refitted twice.
    std::vector<int> inliers;
    for (int pass = 0; pass < 3; ++pass) {
      inliers.clear();
      const Eigen::Vector3f n = plane.head<3>().cast<float>();
      for (int v : pool) {
        if (std::abs(n.dot(vox_.centre[v]) + static_cast<float>(plane(3))) < o_.plane_distance &&
            std::abs(n.dot(vox_.normal[v])) >= cos_agree) {
          inliers.push_back(v);
        }
      }
      if (inliers.size() < 3 || pass == 2) break;
      plane = FitPlane(vox_.centre, inliers);
    }
    // RANSAC returns (about) the largest plane left: when that is smaller than a wall, stop.
    if (static_cast<double>(inliers.size()) < min_inliers) break;
    if (std::abs(plane(2)) > Sin(o_.wall_max_tilt_deg)) {
      for (int v : inliers) state_[v] = kNotWall;
      continue;
    }
    // Connected pieces of the plane become wall instances when long and tall enough.
    const Eigen::Vector3d u = AlongWall(plane.head<3>());
    const double cell = 2 * o_.voxel_size;
    // Stretches of the plane occupied only under the roof are beam faces: a wall (door
    // lintels included) also has faces below the beams. They leave the pool.
    {
      std::map<int, std::set<int>> low;
      for (int v : inliers) {
        if (in_roof_band_[v]) continue;
        low[static_cast<int>(std::floor(u.dot(vox_.centre[v].cast<double>()) / cell))].insert(
            static_cast<int>(std::floor(vox_.centre[v].z() / cell)));
      }
      // A lintel over a tall door is occupied only in the band too, but a wall continues
      // on both sides of it; a beam over a row of columns meets only narrow faces.
      std::set<int> walled;
      for (const auto& [k, rows] : low) {
        if (rows.size() >= 2) walled.insert(k);
      }
      // Kept stretches, decided once per stretch (not per voxel): walled ones, and lintels
      // (gaps of at most 5 m between runs of at least 2 m of walled stretches).
      const int run = static_cast<int>(std::ceil(2.0 / cell)), span = static_cast<int>(std::ceil(5.0 / cell));
      auto run_from = [&](int k, int step) {
        int n = 0;
        while (walled.count(k + step * n)) ++n;
        return n;
      };
      std::set<int> keep_stretch = walled;
      for (auto it = walled.begin(); it != walled.end() && std::next(it) != walled.end(); ++it) {
        const int left = *it, right = *std::next(it);
        if (right - left > 1 && right - left <= span && run_from(left, -1) >= run && run_from(right, +1) >= run) {
          for (int k = left + 1; k < right; ++k) keep_stretch.insert(k);
        }
      }
      std::vector<int> kept;
      for (int v : inliers) {
        const int k = static_cast<int>(std::floor(u.dot(vox_.centre[v].cast<double>()) / cell));
        if (keep_stretch.count(k)) {
          kept.push_back(v);
        } else {
          state_[v] = kNotWall;
        }
      }
      inliers = std::move(kept);
    }
    std::vector<Eigen::Vector2d> st;
    for (int v : inliers) st.emplace_back(u.dot(vox_.centre[v].cast<double>()), vox_.centre[v].z());
    int count = 0;
    const std::vector<int> component =
        GridComponents(st, cell, std::max(1, static_cast<int>(std::ceil(o_.wall_gap / cell))), &count);
    std::vector<Wall> pieces(count);
    for (std::size_t i = 0; i < inliers.size(); ++i) pieces[component[i]].voxels.push_back(inliers[i]);
    // Per piece and height row of the grid: occupied length along the wall.
    std::vector<std::map<int, std::set<int>>> rows(count);
    for (std::size_t i = 0; i < inliers.size(); ++i) {
      rows[component[i]][static_cast<int>(std::floor(st[i].y() / cell))].insert(static_cast<int>(std::floor(st[i].x() / cell)));
    }
    for (int k = 0; k < count; ++k) {
      Wall& piece = pieces[k];
      piece.plane = plane;
      UpdateExtent(vox_.centre, &piece);
      // A wall is long over most of its height (a column face beside a crate is not).
      int long_rows = 0;
      for (const auto& [row, cells] : rows[k]) long_rows += cells.size() * cell >= o_.wall_min_length;
      // Walls are solid where seen; frames (scaffold towers, racks) fill little of their rectangle.
      std::size_t filled = 0;
      for (const auto& [row, cells] : rows[k]) filled += cells.size();
      const double area_cells = std::max(1.0, std::ceil((piece.s_max - piece.s_min) / cell) *
                                                  std::ceil((piece.z_max - piece.z_min) / cell));
      const bool wall = piece.s_max - piece.s_min >= o_.wall_min_length && long_rows * cell >= o_.wall_min_height &&
                        static_cast<double>(filled) >= o_.wall_min_fill * area_cells;
      for (int v : piece.voxels) state_[v] = wall ? kWall : kNotWall;
      if (wall) walls_.push_back(std::move(piece));
    }
  }
  out_.timings["wall_planes_tried"] = round;
}

void Segmenter::RefitFace(Wall* w) const {
  // One face seen: the plane through all of it, not through the piece that started it (survey
  // drift bends a long face by centimetres), from voxels on it only (not pipes or absorbed
  // corners), kept vertical as walls are.
  for (int pass = 0; pass < 2; ++pass) {
    std::vector<int> on;
    for (int v : w->voxels) {
      if (std::abs(w->plane.head<3>().dot(vox_.centre[v].cast<double>()) + w->plane(3)) < 2 * o_.plane_distance) on.push_back(v);
    }
    if (on.size() < 3) return;
    const Eigen::Vector4d fit = FitPlane(vox_.centre, on);
    const double norm = fit.head<2>().norm();
    if (norm < 0.5) return;
    const double nx = fit(0) / norm, ny = fit(1) / norm;
    double offset = 0;
    for (int v : on) offset -= nx * vox_.centre[v].x() + ny * vox_.centre[v].y();
    w->plane = Eigen::Vector4d(nx, ny, 0, offset / static_cast<double>(on.size()));
  }
}

Segmenter::FloorGrid Segmenter::GroundGrid() const {
  FloorGrid g;
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  const auto ground = static_cast<std::uint8_t>(Label::kGround);
  for (std::size_t i = 0; i < points_.size(); ++i) {
    if (out_.label[i] == ground) lo = lo.cwiseMin(points_[i].head<2>().cast<double>()), hi = hi.cwiseMax(points_[i].head<2>().cast<double>());
  }
  if (!(lo.array() <= hi.array()).all()) return g;
  g.cell = std::max(2 * o_.voxel_size, std::sqrt((hi - lo).prod() / 1e7));
  g.origin = lo;
  g.cols = static_cast<int>((hi.x() - lo.x()) / g.cell) + 1, g.rows = static_cast<int>((hi.y() - lo.y()) / g.cell) + 1;
  return g;
}

void Segmenter::BuildFloorGrid() {
  FloorGrid& g = floor_grid_;
  g = GroundGrid();
  if (g.empty()) return;
  g.seen.assign(static_cast<std::size_t>(g.cols) * g.rows, 0);
  for (std::size_t i = 0; i < points_.size(); ++i) {
    if (out_.label[i] != static_cast<std::uint8_t>(Label::kGround)) continue;
    const int c = std::min(g.cols - 1, static_cast<int>((points_[i].x() - g.origin.x()) / g.cell));
    const int r = std::min(g.rows - 1, static_cast<int>((points_[i].y() - g.origin.y()) / g.cell));
    g.seen[static_cast<std::size_t>(r) * g.cols + c] = 1;
  }
}

bool Segmenter::FloorOnBothSides(const Eigen::Vector4d& a, double s0, double s1, double d0, double d1) const {
  const Eigen::Vector3d n = a.head<3>(), u = AlongWall(n);
  const double margin = 2 * floor_grid_.cell;
  int samples = 0, both = 0;
  const int steps = std::max(1, static_cast<int>(std::ceil((s1 - s0) / 0.5)));
  for (int k = 0; k <= steps; ++k) {
    const Eigen::Vector3d on = u * (s0 + (s1 - s0) * k / steps) - n * a(3);
    ++samples;
    both += floor_grid_.At((on + n * (d0 - margin)).head<2>()) && floor_grid_.At((on + n * (d1 + margin)).head<2>());
  }
  return samples > 0 && 2 * both >= samples;
}

void Segmenter::MergeWalls() {
  // The two faces of one wall (and pieces of one face) become one instance.
  const int n = static_cast<int>(walls_.size());
  Dsu dsu(n);
  std::vector<std::uint8_t> paired(n, 0), clutter(n, 0);
  std::vector<Eigen::Vector3d> centre(n, Eigen::Vector3d::Zero());
  for (int i = 0; i < n; ++i) {
    for (int v : walls_[i].voxels) centre[i] += vox_.centre[v].cast<double>();
    centre[i] /= static_cast<double>(walls_[i].voxels.size());
  }
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      const Wall &a = walls_[i], &b = walls_[j];
      const Eigen::Vector3d na = a.plane.head<3>(), nb = b.plane.head<3>();
      // 10°: a plane RANSAC fits across a recess (front face on one side, the set-back face on
      // the other) leans by atan(depth / width), ~6° for a 15 cm niche 1.5 m wide.
      if (i == j || std::abs(na.dot(nb)) < Cos(10.0)) continue;
      const bool parallel = std::abs(na.dot(nb)) >= Cos(5.0);
      const double offset = std::abs(na.dot(centre[j]) + a.plane(3));
      const Eigen::Vector3d u = AlongWall(na);
      double bs_min = std::numeric_limits<double>::infinity(), bs_max = -bs_min;
      for (int v : b.voxels) {
        const double s = u.dot(vox_.centre[v].cast<double>());
        bs_min = std::min(bs_min, s), bs_max = std::max(bs_max, s);
      }
      const double overlap = std::min(a.s_max, bs_max) - std::max(a.s_min, bs_min);
      // A low face standing just before a taller one, within its length, that does not reach
      // the band under the roof is the front of a cabinet, a board or a machine against the wall.
      const bool low = !roof_found_ || b.z_max < RoofZ(centre[j].x(), centre[j].y()) - o_.roof_band;
      if (parallel && low && b.z_max < a.z_max - 0.5 && offset < 2 * o_.wall_max_thickness &&
          overlap > 0.8 * (bs_max - bs_min)) {
        clutter[j] = 1;
        continue;
      }
      if (j < i) continue;
      if (offset > o_.wall_max_thickness) continue;
      const double z_overlap = std::min(a.z_max, b.z_max) - std::max(a.z_min, b.z_min);
      // The two faces of one wall span the same heights; a cabinet's front or a pipe run before
      // a wall does not.
      const double height = std::max(a.z_max, b.z_max) - std::min(a.z_min, b.z_min);
      const double tolerance = std::max(0.5, 0.15 * height);
      const bool same_span = std::abs(a.z_max - b.z_max) < tolerance && std::abs(a.z_min - b.z_min) < tolerance;
      if (overlap > 0.5 * std::min(a.s_max - a.s_min, bs_max - bs_min) && z_overlap > 0 && same_span) {
        dsu.Join(i, j);
        // Two faces when the room is on both sides; else one face seen twice (survey drift).
        const double d_b = na.dot(centre[j]) + a.plane(3);
        if (offset > o_.voxel_size &&
            FloorOnBothSides(a.plane, std::max(a.s_min, bs_min), std::min(a.s_max, bs_max), std::min(0.0, d_b), std::max(0.0, d_b))) {
          paired[i] = paired[j] = 1;
        }
        continue;
      }
      // Pieces of one face apart along the wall, the gap hidden behind another wall or a column
      // in front (a room built against an outer wall, a pilaster): one wall.
      if (!parallel || overlap >= 0 || z_overlap <= 0 || offset > 2 * o_.plane_distance) continue;
      const double gap_lo = std::min(a.s_max, bs_max), gap_hi = std::max(a.s_min, bs_min);
      const double inside = na.dot(centroid_) + a.plane(3);
      auto hides = [&](double s0, double s1, double front, double min_front) {
        return std::min(s0, s1) <= gap_lo + o_.voxel_size && std::max(s0, s1) >= gap_hi - o_.voxel_size &&
               front * inside > 0 && std::abs(front) > min_front && std::abs(front) < o_.wall_occluder_distance;
      };
      bool hidden = false;
      for (int k = 0; k < n && !hidden; ++k) {
        if (k == i || k == j) continue;
        const Wall& c = walls_[k];
        const Eigen::Vector3d uc = AlongWall(c.plane.head<3>());
        const Eigen::Vector3d mid = uc * (0.5 * (c.s_min + c.s_max)) - c.plane.head<3>() * c.plane(3);
        const double s0 = u.dot(mid + uc * (0.5 * (c.s_max - c.s_min))), s1 = u.dot(mid - uc * (0.5 * (c.s_max - c.s_min)));
        const double front = na.dot(mid) + a.plane(3);
        // Or the gap is a recess: a parallel face set back into the wall spans it.
        const bool recess = std::abs(na.dot(c.plane.head<3>())) > Cos(5.0) && std::abs(front) < o_.wall_max_thickness &&
                            std::min(s0, s1) <= gap_lo + o_.voxel_size && std::max(s0, s1) >= gap_hi - o_.voxel_size;
        hidden = recess || hides(s0, s1, front, o_.wall_max_thickness);
      }
      for (const Column& c : columns_) {
        if (hidden) break;
        const ColumnSection& cs = c.section;
        const Eigen::Vector3d mid(cs.centre.x(), cs.centre.y(), 0.5 * (a.z_min + a.z_max));
        const double half = cs.round ? 0.5 * cs.width
                                     : 0.5 * (std::abs(std::cos(cs.yaw) * u.x() + std::sin(cs.yaw) * u.y()) * cs.width +
                                              std::abs(-std::sin(cs.yaw) * u.x() + std::cos(cs.yaw) * u.y()) * cs.depth);
        hidden = hides(u.dot(mid) - half, u.dot(mid) + half, na.dot(mid) + a.plane(3), 0.0);
      }
      // Or the gap is no passage: the room's floor is not seen on both sides of it (a door in
      // an outer wall, a stretch the survey did not see). A passage keeps the pieces apart.
      if (!hidden && gap_hi - gap_lo < o_.wall_occluder_distance) {
        hidden = !FloorOnBothSides(a.plane, gap_lo, gap_hi, a.face_lo, a.face_hi);
      }
      if (hidden) dsu.Join(i, j);
    }
  }
  std::vector<Wall> merged;
  std::vector<int> slot(n, -1);
  for (int i = 0; i < n; ++i) {
    if (clutter[i]) {
      for (int v : walls_[i].voxels) state_[v] = kNotWall;
      continue;
    }
    const int r = dsu.Find(i);
    if (slot[r] < 0) {
      slot[r] = static_cast<int>(merged.size());
      merged.push_back(walls_[r]);
      merged.back().voxels.clear();
    }
    Wall& m = merged[slot[r]];
    m.two_faces = m.two_faces || walls_[i].two_faces || paired[i];
    m.voxels.insert(m.voxels.end(), walls_[i].voxels.begin(), walls_[i].voxels.end());
  }
  for (Wall& w : merged) {
    if (!w.two_faces) RefitFace(&w);
    UpdateExtent(vox_.centre, &w);
  }
  walls_ = std::move(merged);
}

void Segmenter::AbsorbIntoWalls() {
  // Voxels near a wall face with a mixed normal (corners, edges) join that wall.
  const double reach = 1.5 * o_.plane_distance;
  for (std::size_t v = 0; v < state_.size(); ++v) {
    if (state_[v] == kWall || state_[v] == kColumn) continue;
    const Eigen::Vector3d p = vox_.centre[v].cast<double>();
    const Eigen::Vector3f& nv = vox_.normal[v];
    for (Wall& w : walls_) {
      // Not faces square to the wall (a pilaster's sides, a crossing wall): they stay free.
      if (nv.allFinite() && std::abs(nv.z()) < 0.5 && std::abs(nv.cast<double>().dot(w.plane.head<3>())) < 0.5) continue;
      const double d = w.plane.head<3>().dot(p) + w.plane(3);
      if (d < w.face_lo - reach || d > w.face_hi + reach) continue;
      const double s = AlongWall(w.plane.head<3>()).dot(p);
      if (s < w.s_min - o_.voxel_size || s > w.s_max + o_.voxel_size || p.z() < w.z_min - o_.voxel_size ||
          p.z() > w.z_max + o_.voxel_size) {
        continue;
      }
      w.voxels.push_back(static_cast<int>(v));
      state_[v] = kWall;
      break;
    }
  }
}

void Segmenter::Risers(int ground_id) {
  // The vertical faces between two floor levels (the front of a dock, the sides of a ramp)
  // are ground: unlabelled points with floor both below and at or above them close by.
  if (!ground_found_) return;
  const std::size_t n = points_.size();
  const auto ground = static_cast<std::uint8_t>(Label::kGround);
  const FloorGrid grid = GroundGrid();
  if (grid.empty()) return;
  const Eigen::Vector2d lo = grid.origin;
  const double cell = grid.cell;
  const int w = grid.cols, h = grid.rows;
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> z_min(static_cast<std::size_t>(w) * h, inf), z_max(z_min.size(), -inf);
  auto cell_of = [&](const Eigen::Vector3f& p, int* cx, int* cy) {
    *cx = static_cast<int>(std::floor((p.x() - lo.x()) / cell)), *cy = static_cast<int>(std::floor((p.y() - lo.y()) / cell));
  };
  for (std::size_t i = 0; i < n; ++i) {
    if (out_.label[i] != ground) continue;
    int cx, cy;
    cell_of(points_[i], &cx, &cy);
    const std::size_t c = static_cast<std::size_t>(std::clamp(cy, 0, h - 1)) * w + std::clamp(cx, 0, w - 1);
    z_min[c] = std::min(z_min[c], points_[i].z()), z_max[c] = std::max(z_max[c], points_[i].z());
  }
  const float tolerance = static_cast<float>(o_.surface_band), max_step = static_cast<float>(o_.min_room_height);
  ParallelFor(n, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      if (!finite_[i] || out_.label[i] != 0 || out_.instance[i] >= 0) continue;
      const Eigen::Vector3f& p = points_[i];
      int cx, cy;
      cell_of(p, &cx, &cy);
      float below = inf, above = -inf;
      for (int y = std::max(0, cy - 1); y <= std::min(h - 1, cy + 1); ++y) {
        for (int x = std::max(0, cx - 1); x <= std::min(w - 1, cx + 1); ++x) {
          const std::size_t c = static_cast<std::size_t>(y) * w + x;
          if (z_min[c] <= p.z()) below = std::min(below, z_min[c]);
          if (z_max[c] >= p.z() - tolerance) above = std::max(above, z_max[c]);
        }
      }
      if (below < inf && above > -inf && above - below > tolerance && above - below < max_step) {
        out_.label[i] = ground, out_.instance[i] = ground_id;
      }
    }
  }, 8192);
}

void Segmenter::Finish() {
  const std::size_t n = points_.size();
  // Instances in the order columns, walls, ground, roof; empty ones are dropped at the end.
  std::vector<SiteInstance> list;
  std::vector<Eigen::Vector3d> axes;
  std::vector<std::int32_t> voxel_instance(vox_.centre.size(), -1);
  for (const Column& c : columns_) {
    for (int v : c.voxels) voxel_instance[v] = static_cast<std::int32_t>(list.size());
    list.push_back(c.instance);
    axes.push_back(c.axis);
  }
  const int first_wall = static_cast<int>(list.size());
  for (const Wall& w : walls_) {
    for (int v : w.voxels) voxel_instance[v] = static_cast<std::int32_t>(list.size());
    SiteInstance in;
    in.label = Label::kWall;
    const Eigen::Vector3d face = w.plane.head<3>();
    const Eigen::Vector3d u = AlongWall(face);
    // Middle of the wall's rectangle, halfway between its faces.
    in.centre = u * (0.5 * (w.s_min + w.s_max)) + face * (0.5 * (w.d_min + w.d_max) - w.plane(3));
    in.centre.z() = 0.5 * (w.z_min + w.z_max);
    // Free side: towards the map's centroid (the inside of the building).
    in.normal = face.dot(centroid_ - in.centre) < 0 ? -face : face;
    in.yaw = std::atan2(u.y(), u.x());
    in.size = Eigen::Vector3d(w.s_max - w.s_min, w.d_max - w.d_min, w.z_max - w.z_min);
    list.push_back(in);
    axes.push_back(Eigen::Vector3d::Zero());
  }
  const int ground_id = static_cast<int>(list.size()), roof_id = ground_id + 1;
  for (Label surface : {Label::kGround, Label::kRoof}) {
    SiteInstance in;
    in.label = surface;
    in.normal = surface == Label::kGround ? out_.ground_normal : out_.roof_normal;
    list.push_back(in);
    axes.push_back(Eigen::Vector3d::Zero());
  }

  // What hangs under the roof is roof where it is attached to it (beams, soffits: their sides
  // rise to it), not where it hangs free (pipes, trays on brackets, lamps).
  std::vector<std::uint8_t> attached(vox_.centre.size(), 0);
  if (roof_found_) {
    std::vector<int> band;
    for (std::size_t v = 0; v < state_.size(); ++v) {
      if (in_roof_band_[v] && state_[v] != kWall && state_[v] != kColumn) band.push_back(static_cast<int>(v));
    }
    std::vector<std::uint8_t> touches(vox_.centre.size(), 0);  // within two voxels of the roof cloth
    for (int v : band) {
      const Eigen::Vector3f& c = vox_.centre[v];
      touches[v] = attached[v] = RoofZ(c.x(), c.y()) - c.z() < 2 * o_.voxel_size;  // fragments too small to cluster
    }
    for (const auto& cluster : Clusters(band)) {
      const bool roof = std::any_of(cluster.begin(), cluster.end(), [&](int v) { return touches[v] != 0; });
      for (int v : cluster) attached[v] = roof;
    }
  }

  // Per point: its voxel's instance, except points closer to the floor or roof cloth than to
  // the wall face they were grouped with (corners), and beams under the roof.
  const auto ground = static_cast<std::uint8_t>(Label::kGround), roof = static_cast<std::uint8_t>(Label::kRoof);
  ParallelFor(n, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      if (!finite_[i]) continue;
      std::uint8_t& label = out_.label[i];
      std::int32_t& instance = out_.instance[i];
      if (label == ground || label == roof) {
        instance = label == ground ? ground_id : roof_id;
        // The foot and head of a wall: closer to a wall face than to the cloth.
        const float cloth = label == ground ? ground_.distance[i] : roof_.distance[i];
        const Eigen::Vector3d p = points_[i].cast<double>();
        for (std::size_t k = 0; k < walls_.size(); ++k) {
          const Wall& w = walls_[k];
          const double d = w.plane.head<3>().dot(p) + w.plane(3);
          if (d < w.face_lo - 2 * o_.plane_distance || d > w.face_hi + 2 * o_.plane_distance) continue;
          const double s = AlongWall(w.plane.head<3>()).dot(p);
          // The wall's lowest and highest voxels sit a voxel or two off the floor and roof.
          if (s < w.s_min || s > w.s_max || p.z() < w.z_min - 2 * o_.voxel_size || p.z() > w.z_max + 2 * o_.voxel_size) continue;
          if (FaceDistance(w, d) < cloth) {
            label = static_cast<std::uint8_t>(Label::kWall), instance = first_wall + static_cast<std::int32_t>(k);
            break;
          }
        }
        continue;
      }
      const int v = vox_.of_point[i];
      const int id = v >= 0 ? voxel_instance[v] : -1;
      const bool near_floor = ground_found_ && ground_.distance[i] < o_.surface_band;
      const bool near_roof = roof_found_ && roof_.distance[i] < o_.surface_band;
      double keep = 0.5 * o_.surface_band;  // points closer than this to the cloth are floor/roof
      if (id >= first_wall) {
        const Wall& w = walls_[id - first_wall];
        const double d = w.plane.head<3>().cast<float>().dot(points_[i]) + w.plane(3);
        keep = FaceDistance(w, d);
        // Away from its foot and head a wall's face is wall: where the cloth hangs on a wall
        // (cells beyond the face hold only wall points) it would be close to the cloth.
        const double z = points_[i].z();
        if (z - w.z_min > 2 * o_.voxel_size && w.z_max - z > 2 * o_.voxel_size) keep = 0;
      }
      if (near_floor && ground_.distance[i] < keep) {
        label = ground, instance = ground_id;
      } else if (near_roof && roof_.distance[i] < keep) {
        label = roof, instance = roof_id;
      } else if (id >= 0) {
        label = static_cast<std::uint8_t>(list[id].label), instance = id;
      } else if (roof_found_ && roof_.distance[i] < o_.roof_band && (v < 0 || attached[v])) {
        label = roof, instance = roof_id;
      }
    }
  }, 8192);

  Risers(ground_id);

  // Counts and bounds in one pass, then ids renumbered over the non-empty instances.
  std::vector<std::int64_t> count(list.size(), 0);
  std::vector<Eigen::Vector3d> lo(list.size(), Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()));
  std::vector<Eigen::Vector3d> hi(list.size(), -lo[0]);
  for (std::size_t i = 0; i < n; ++i) {
    const int id = out_.instance[i];
    if (id < 0) continue;
    ++count[id];
    lo[id] = lo[id].cwiseMin(points_[i].cast<double>());
    hi[id] = hi[id].cwiseMax(points_[i].cast<double>());
  }
  std::vector<std::int32_t> remap(list.size(), -1);
  for (std::size_t k = 0; k < list.size(); ++k) {
    if (count[k] == 0) continue;
    SiteInstance in = list[k];
    in.id = static_cast<int>(out_.instances.size());
    remap[k] = in.id;
    in.bbox_min = lo[k], in.bbox_max = hi[k];
    if (in.label == Label::kGround || in.label == Label::kRoof) {
      in.centre = 0.5 * (lo[k] + hi[k]);
      in.size = hi[k] - lo[k];
    }
    out_.instances.push_back(in);
    out_.instance_points.push_back(count[k]);
    out_.column_axis.push_back(axes[k]);
  }
  for (std::int32_t& id : out_.instance) {
    if (id >= 0) id = remap[id];
  }
}

Segmentation Segmenter::Run() {
  const std::size_t n = points_.size();
  out_.label.assign(n, 0);
  out_.instance.assign(n, -1);
  finite_.assign(n, 0);
  std::size_t finite_count = 0;
  z_lo_ = std::numeric_limits<double>::infinity(), z_hi_ = -z_lo_;
  for (std::size_t i = 0; i < n; ++i) {
    finite_[i] = points_[i].allFinite();
    if (!finite_[i]) continue;
    ++finite_count;
    centroid_ += points_[i].cast<double>();
    z_lo_ = std::min(z_lo_, double(points_[i].z())), z_hi_ = std::max(z_hi_, double(points_[i].z()));
  }
  if (finite_count == 0) return out_;
  centroid_ /= static_cast<double>(finite_count);

  auto t = Clock::now();
  GroundAndRoof();
  out_.timings["ground_roof"] = Since(t);
  BuildFloorGrid();
  t = Clock::now();
  FindColumns(false);  // free-standing columns before the wall planes cut through them
  out_.timings["columns_free"] = Since(t);
  t = Clock::now();
  FindWalls();
  MergeWalls();
  AbsorbIntoWalls();
  out_.timings["walls"] = Since(t);
  t = Clock::now();
  FindColumns(true);  // columns on walls (pilasters) and in clutter, with the walls removed
  MergeWalls();        // again: pieces of a face apart behind a pilaster found just now
  out_.timings["columns_attached"] = Since(t);
  Finish();
  return std::move(out_);
}

}  // namespace

std::vector<std::uint8_t> FarFromTheMap(const std::vector<Eigen::Vector3f>& points) {
  std::vector<std::uint8_t> far(points.size(), 0);
  for (int axis = 0; axis < 3; ++axis) {
    std::vector<double> values;
    values.reserve(points.size());
    for (const auto& p : points) {
      if (p.allFinite()) values.push_back(p[axis]);
    }
    if (values.empty()) return far;
    const double lo = Quantile(values, 0.001), hi = Quantile(values, 0.999);
    const double margin = 0.5 * (hi - lo) + 1.0;
    for (std::size_t i = 0; i < points.size(); ++i) {
      const float v = points[i][axis];
      far[i] |= std::isfinite(v) && (v < lo - margin || v > hi + margin);
    }
  }
  return far;
}

Segmentation Segment(const SegmentOptions& options, const std::vector<Eigen::Vector3f>& points) {
  options.Check();
  // PCL reports each degenerate RANSAC sample as an error; they are expected here, so silence it.
  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);
  const auto t = Clock::now();
  const std::vector<std::uint8_t> far = FarFromTheMap(points);
  const std::size_t far_points = std::count(far.begin(), far.end(), 1);
  Segmentation s;
  if (far_points == 0) {
    s = Segmenter(options, points).Run();
  } else {
    // Left out as non-finite points are: every step skips them, and they stay label 0.
    std::vector<Eigen::Vector3f> kept = points;
    Eigen::Vector3f far_sample = Eigen::Vector3f::Zero();
    for (std::size_t i = 0; i < kept.size(); ++i) {
      if (!far[i]) continue;
      far_sample = kept[i];
      kept[i].setConstant(std::numeric_limits<float>::quiet_NaN());
    }
    spdlog::warn("segment: {} point(s) far outside the map left unlabelled (e.g. ({:.4g}, {:.4g}, {:.4g}))",
                 far_points, far_sample.x(), far_sample.y(), far_sample.z());
    s = Segmenter(options, kept).Run();
  }
  s.far_points = far_points;
  s.timings["total"] = Since(t);
  return s;
}

}  // namespace mavis
