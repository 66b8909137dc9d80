#include "flight/planning/scan_path.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/stats.h"

namespace mavis {

void ScanPathOptions::Check() const {
  MAVIS_CHECK_INPUT(gsd_mm_per_px > 0, "scan path: gsd_mm_per_px must be positive, got {}", gsd_mm_per_px);
  MAVIS_CHECK_INPUT(shooting_distance >= 0, "scan path: shooting_distance must be >= 0, got {}", shooting_distance);
  MAVIS_CHECK_INPUT(min_distance > 0 && max_distance >= min_distance,
                    "scan path: need 0 < min_distance <= max_distance, got {} and {}", min_distance, max_distance);
  MAVIS_CHECK_INPUT(overlap_turns >= 0 && overlap_turns < 0.9, "scan path: overlap_turns must be in [0, 0.9), got {}",
                    overlap_turns);
  MAVIS_CHECK_INPUT(overlap_strips >= 0 && overlap_strips < 0.9,
                    "scan path: overlap_strips must be in [0, 0.9), got {}", overlap_strips);
  MAVIS_CHECK_INPUT(ground_margin >= 0 && roof_margin >= 0, "scan path: ground_margin and roof_margin must be >= 0");
  MAVIS_CHECK_INPUT(edge_stretch >= 0 && edge_stretch <= 1, "scan path: edge_stretch must be in [0, 1], got {}",
                    edge_stretch);
  MAVIS_CHECK_INPUT(edge_margin >= 0, "scan path: edge_margin must be >= 0, got {}", edge_margin);
  MAVIS_CHECK_INPUT(min_waypoints_per_turn >= 3, "scan path: min_waypoints_per_turn must be >= 3, got {}",
                    min_waypoints_per_turn);
}

Eigen::Quaterniond CameraRotationFromYaw(double yaw) {
  Eigen::Matrix3d r;
  r.col(0) = Eigen::Vector3d(std::sin(yaw), -std::cos(yaw), 0.0);
  r.col(1) = Eigen::Vector3d(0.0, 0.0, -1.0);
  r.col(2) = Eigen::Vector3d(std::cos(yaw), std::sin(yaw), 0.0);
  return Eigen::Quaterniond(r);
}

double ScanPath::Length() const {
  double length = 0.0;
  for (std::size_t i = 1; i < waypoints.size(); ++i)
    length += (waypoints[i].position - waypoints[i - 1].position).norm();
  return length;
}

double ShootingDistance(const Camera& camera, const ScanPathOptions& options) {
  options.Check();
  const double d = options.shooting_distance > 0 ? options.shooting_distance
                                                 : ShootingDistanceForGsd(camera, options.gsd_mm_per_px);
  return std::clamp(d, options.min_distance, options.max_distance);
}

ScanPath ColumnSpiral(const SiteInstance& column, const Camera& camera, double h_min, double h_max,
                      const ScanPathOptions& options, double start_angle) {
  MAVIS_CHECK_INPUT(h_max >= h_min, "scan path: column {}: empty safe band [{}, {}]", column.id, h_min, h_max);
  ScanPath path;
  path.instance = column.id;
  path.distance = ShootingDistance(camera, options);
  path.footprint = FootprintAt(FovFromIntrinsics(camera), path.distance);
  // Circular sections use the radius, rectangular ones the half diagonal, so D is a lower bound.
  const double r = column.round ? 0.5 * column.size.x() : 0.5 * std::hypot(column.size.x(), column.size.y());
  const double r_spiral = r + path.distance;
  const double step_h = path.footprint.height * (1.0 - options.overlap_turns);
  const double step_w = path.footprint.width * (1.0 - options.overlap_strips);
  const int n = std::max(1, static_cast<int>(std::ceil((h_max - h_min) / step_h - 1e-9)));
  const int m = std::max(options.min_waypoints_per_turn, static_cast<int>(std::ceil(2.0 * M_PI * r / step_w)));
  path.turns = n;
  path.per_turn = m;
  const Eigen::Vector2d c = column.centre.head<2>();
  // level_ends: two more turns, the climb shifted by one turn and clamped to the band, so the
  // first and last turns are level and every bearing is seen at h_min and at h_max.
  const int extra = options.level_ends ? 2 : 0;
  const double shift = options.level_ends ? 1.0 : 0.0;
  for (int i = 0; i <= m * (n + extra); ++i) {
    const double theta = 2.0 * M_PI * i / m;
    const double a = theta + start_angle;
    ScanWaypoint w;
    const double z = std::clamp((h_max - h_min) / n * (theta / (2.0 * M_PI) - shift) + h_min, h_min, h_max);
    w.position = Eigen::Vector3d(c.x() + r_spiral * std::cos(a), c.y() + r_spiral * std::sin(a), z);
    w.yaw = std::remainder(a + M_PI, 2.0 * M_PI);
    path.waypoints.push_back(w);
  }
  return path;
}

std::vector<Eigen::Vector2i> CoverageGridPath(const std::vector<std::vector<bool>>& free_cells,
                                              Eigen::Vector2i start) {
  const int rows = static_cast<int>(free_cells.size());
  const int cols = rows > 0 ? static_cast<int>(free_cells[0].size()) : 0;
  std::vector<double> value(rows * cols);
  int uncovered = 0;
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      const bool free = free_cells[r][c];
      value[r * cols + c] = free ? 50.0 / (c + 1) : -1000.0;
      uncovered += free;
    }
  std::vector<Eigen::Vector2i> path;
  if (uncovered == 0) return path;
  auto inside = [&](int r, int c) { return r >= 0 && r < rows && c >= 0 && c < cols; };
  if (!inside(start.x(), start.y()) || !free_cells[start.x()][start.y()]) {
    start = Eigen::Vector2i(-1, -1);
    for (int c = 0; c < cols && start.x() < 0; ++c)
      for (int r = 0; r < rows; ++r)
        if (free_cells[r][c]) { start = Eigen::Vector2i(r, c); break; }
  }
  // Orthogonal moves first so ties keep the sweep on straight rows and columns.
  static constexpr int kDr[8] = {1, -1, 0, 0, 1, 1, -1, -1};
  static constexpr int kDc[8] = {0, 0, 1, -1, 1, -1, 1, -1};
  Eigen::Vector2i cur = start;
  value[cur.x() * cols + cur.y()] = 0.0;
  --uncovered;
  path.push_back(cur);
  int last_dir = 0;
  while (uncovered > 0) {
    int best = -1;
    double best_value = 0.0;
    // Prefer continuing the last direction among equals.
    for (int k = -1; k < 8; ++k) {
      const int d = k < 0 ? last_dir : k;
      const int r = cur.x() + kDr[d], c = cur.y() + kDc[d];
      if (!inside(r, c)) continue;
      const double v = value[r * cols + c];
      if (v > best_value + 1e-12) { best_value = v; best = d; }
    }
    if (best >= 0) {
      cur += Eigen::Vector2i(kDr[best], kDc[best]);
      last_dir = best;
      value[cur.x() * cols + cur.y()] = 0.0;
      --uncovered;
      path.push_back(cur);
      continue;
    }
    // Dead end: breadth-first over free cells to the nearest uncovered one.
    std::vector<int> parent(rows * cols, -2);
    std::deque<int> queue{cur.x() * cols + cur.y()};
    parent[queue.front()] = -1;
    int target = -1;
    while (!queue.empty() && target < 0) {
      const int i = queue.front();
      queue.pop_front();
      for (int d = 0; d < 8; ++d) {
        const int r = i / cols + kDr[d], c = i % cols + kDc[d];
        if (!inside(r, c) || !free_cells[r][c] || parent[r * cols + c] != -2) continue;
        parent[r * cols + c] = i;
        if (value[r * cols + c] > 0) { target = r * cols + c; break; }
        queue.push_back(r * cols + c);
      }
    }
    if (target < 0) break;  // the rest is unreachable through free cells
    std::vector<int> back;
    for (int i = target; parent[i] != -1; i = parent[i]) back.push_back(i);
    for (auto it = back.rbegin(); it != back.rend(); ++it) {
      cur = Eigen::Vector2i(*it / cols, *it % cols);
      if (value[*it] > 0) { value[*it] = 0.0; --uncovered; }
      path.push_back(cur);
    }
  }
  return path;
}

double WallFront(const std::vector<Eigen::Vector3d>& points, const Eigen::Vector3d& n) {
  MAVIS_CHECK_INPUT(!points.empty(), "scan path: no wall points to find the front face from");
  std::vector<double> offsets;
  offsets.reserve(points.size());
  for (const Eigen::Vector3d& p : points) offsets.push_back(n.dot(p));
  return Quantile(std::move(offsets), 0.98);
}

ScanPath WallCoverage(const SiteInstance& wall, const std::vector<Eigen::Vector3d>& points, const Camera& camera,
                      double h_min, double h_max, const ScanPathOptions& options) {
  MAVIS_CHECK_INPUT(h_max >= h_min, "scan path: wall {}: empty safe band [{}, {}]", wall.id, h_min, h_max);
  ScanPath path;
  path.instance = wall.id;
  path.distance = ShootingDistance(camera, options);
  path.footprint = FootprintAt(FovFromIntrinsics(camera), path.distance);
  Eigen::Vector3d n(wall.normal.x(), wall.normal.y(), 0.0);
  MAVIS_CHECK_INPUT(n.norm() > 1e-6, "scan path: wall {}: normal ({}, {}, {}) has no horizontal part", wall.id,
                    wall.normal.x(), wall.normal.y(), wall.normal.z());
  n.normalize();
  const Eigen::Vector3d u(-n.y(), n.x(), 0.0);
  std::vector<Eigen::Vector3d> corners = points;
  if (corners.empty()) {
    // The rectangle of the instance: length along u, height along z, front face along n.
    const double half_l = 0.5 * wall.size.x(), half_t = 0.5 * wall.size.y();
    const Eigen::Vector3d base = wall.centre + half_t * n;
    for (double sl : {-half_l, half_l})
      for (double sz : {-0.5 * wall.size.z(), 0.5 * wall.size.z()}) corners.push_back(base + sl * u + sz * Eigen::Vector3d::UnitZ());
  }
  const double front = points.empty() ? n.dot(corners.front()) : WallFront(points, n);
  std::vector<cv::Point2f> projected;
  projected.reserve(corners.size());
  for (const auto& p : corners) projected.emplace_back(static_cast<float>(u.dot(p)), static_cast<float>(p.z()));
  const cv::RotatedRect rect = cv::minAreaRect(projected);
  cv::Point2f pts[4];
  rect.points(pts);
  // Rectangle frame: origin corner, e_h the edge closer to horizontal, e_v the other.
  Eigen::Vector2d o(pts[0].x, pts[0].y), e1(pts[1].x - pts[0].x, pts[1].y - pts[0].y),
      e2(pts[3].x - pts[0].x, pts[3].y - pts[0].y);
  if (std::abs(e1.x()) < std::abs(e2.x())) std::swap(e1, e2);
  if (e1.x() < 0) { o += e1; e1 = -e1; }
  if (e2.y() < 0) { o += e2; e2 = -e2; }
  const double len_h = e1.norm(), len_v = e2.norm();
  const Eigen::Vector2d dh = len_h > 0 ? Eigen::Vector2d(e1 / len_h) : Eigen::Vector2d::UnitX();
  const Eigen::Vector2d dv = len_v > 0 ? Eigen::Vector2d(e2 / len_v) : Eigen::Vector2d::UnitY();
  const double step_w = path.footprint.width * (1.0 - options.overlap_strips);
  const double step_h = path.footprint.height * (1.0 - options.overlap_turns);
  // Camera centres span the rectangle shrunk by half a footprint, evenly spaced.
  auto centres = [](double length, double footprint, double step) {
    const double span = std::max(0.0, length - footprint);
    const int count = span > 0 ? static_cast<int>(std::ceil(span / step - 1e-9)) + 1 : 1;
    std::vector<double> out(count);
    for (int i = 0; i < count; ++i) out[i] = count == 1 ? 0.5 * length : 0.5 * footprint + span * i / (count - 1);
    return out;
  };
  const std::vector<double> hs = centres(len_h, path.footprint.width, step_w);
  std::vector<double> vs = centres(len_v, path.footprint.height, step_h);
  const int cols = static_cast<int>(hs.size()), rows = static_cast<int>(vs.size());
  std::vector<std::vector<bool>> free_cells(rows, std::vector<bool>(cols, false));
  std::vector<Eigen::Vector2d> cell_st(rows * cols);
  std::vector<double> cell_distance(rows * cols, path.distance);
  const double z_bottom = std::min({pts[0].y, pts[1].y, pts[2].y, pts[3].y});
  const double z_top = std::max({pts[0].y, pts[1].y, pts[2].y, pts[3].y});
  const double half_w = 0.5 * path.footprint.width, half_h = 0.5 * path.footprint.height;
  // Cells above or below the band move to its edge (a row just outside it would otherwise be
  // lost with the strip it sees); cells that land where a row already flies are obstacles.
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      Eigen::Vector2d st = o + hs[c] * dh + vs[r] * dv;
      const double z = std::clamp(st.y(), h_min, h_max);
      const bool duplicate = r > 0 && std::abs(z - cell_st[(r - 1) * cols + c].y()) < 1e-6;
      st.y() = z;
      cell_st[r * cols + c] = st;
      free_cells[r][c] = !duplicate;
      // Edge cells: the footprint (growing with the distance) must reach the border it is next to.
      double reach_w = 0.0, reach_h = 0.0;
      if (c == 0) reach_w = hs[c] + options.edge_margin;
      if (c == cols - 1) reach_w = std::max(reach_w, len_h - hs[c] + options.edge_margin);
      if (r == 0) reach_h = z - z_bottom + options.edge_margin;
      if (r == rows - 1) reach_h = std::max(reach_h, z_top - z + options.edge_margin);
      const double need =
          path.distance * std::max(half_w > 0 ? reach_w / half_w : 0.0, half_h > 0 ? reach_h / half_h : 0.0);
      cell_distance[r * cols + c] = std::clamp(need, path.distance, path.distance * (1.0 + options.edge_stretch));
    }
  // Rows wholly clamped onto the row below go: as a row of obstacles they would cut the grid in two and
  // leave the rows above unreachable (a band narrower than the wall, as beside a raised loading dock).
  std::vector<int> kept;
  for (int r = 0; r < rows; ++r)
    if (std::find(free_cells[r].begin(), free_cells[r].end(), true) != free_cells[r].end()) kept.push_back(r);
  std::vector<std::vector<bool>> grid;
  for (int r : kept) grid.push_back(free_cells[r]);
  path.turns = static_cast<int>(kept.size());
  path.per_turn = cols;
  for (const Eigen::Vector2i& cell : CoverageGridPath(grid, Eigen::Vector2i(0, 0))) {
    const int index = kept[cell.x()] * cols + cell.y();
    const Eigen::Vector2d st = cell_st[index];
    ScanWaypoint w;
    const double distance = cell_distance[index];
    w.position = st.x() * u + st.y() * Eigen::Vector3d::UnitZ() + (front + distance) * n;
    w.yaw = std::atan2(-n.y(), -n.x());
    path.waypoints.push_back(w);
  }
  return path;
}

std::vector<int> TourOrder(const Eigen::Vector3d& start, const std::vector<Eigen::Vector3d>& entries) {
  const int n = static_cast<int>(entries.size());
  std::vector<int> order;
  std::vector<bool> used(n, false);
  Eigen::Vector3d at = start;
  for (int k = 0; k < n; ++k) {
    int best = -1;
    double best_d = std::numeric_limits<double>::infinity();
    for (int i = 0; i < n; ++i)
      if (!used[i] && (entries[i] - at).norm() < best_d) { best_d = (entries[i] - at).norm(); best = i; }
    used[best] = true;
    order.push_back(best);
    at = entries[best];
  }
  // 2-opt on the open tour with a fixed start: reverse order[i..j] while it shortens the tour.
  auto pos = [&](int k) -> const Eigen::Vector3d& { return k < 0 ? start : entries[order[k]]; };
  bool improved = true;
  while (improved) {
    improved = false;
    for (int i = 0; i < n - 1; ++i)
      for (int j = i + 1; j < n; ++j) {
        const double before = (pos(i - 1) - pos(i)).norm() + (j + 1 < n ? (pos(j) - pos(j + 1)).norm() : 0.0);
        const double after = (pos(i - 1) - pos(j)).norm() + (j + 1 < n ? (pos(i) - pos(j + 1)).norm() : 0.0);
        if (after < before - 1e-9) {
          std::reverse(order.begin() + i, order.begin() + j + 1);
          improved = true;
        }
      }
  }
  return order;
}

}  // namespace mavis
