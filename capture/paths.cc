#include "capture/paths.h"

#include <algorithm>
#include <cmath>
#include <queue>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/parallel.h"

namespace mavis {
namespace {

const SiteInstance& FindInstance(const Site& site, int id) {
  for (const SiteInstance& instance : site.instances) {
    if (instance.id == id) return instance;
  }
  std::string ids;
  for (const SiteInstance& instance : site.instances) {
    if (!ids.empty()) ids.push_back(' ');
    ids.append(std::to_string(instance.id));
  }
  ThrowInput("orbit: instance {} is not in the site (instances: {})", id, ids);
}

// world_from_cam of a level camera at `eye` looking horizontally towards `target`.
Rigid3d LevelLookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  Eigen::Vector3d z = target - eye;
  z.z() = 0;
  z.normalize();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  Eigen::Matrix3d r;
  r << x, z.cross(x), z;
  return {Eigen::Quaterniond(r), eye};
}

// Free-space grid at one height: a cell is free when nothing is closer than the margin.
struct ClearanceGrid {
  Eigen::Vector2d origin;
  double cell = 0.25;
  int nx = 0, ny = 0;
  std::vector<std::uint8_t> free;

  bool Free(int i, int j) const { return i >= 0 && j >= 0 && i < nx && j < ny && free[j * nx + i]; }
  Eigen::Vector2d Centre(int i, int j) const { return origin + cell * Eigen::Vector2d(i + 0.5, j + 0.5); }
  Eigen::Vector2i CellOf(const Eigen::Vector2d& p) const {
    return {std::clamp(int(std::floor((p.x() - origin.x()) / cell)), 0, nx - 1),
            std::clamp(int(std::floor((p.y() - origin.y()) / cell)), 0, ny - 1)};
  }
  bool LineFree(const Eigen::Vector2i& a, const Eigen::Vector2i& b) const {
    const int steps = 2 * std::max(std::abs(b.x() - a.x()), std::abs(b.y() - a.y())) + 1;
    for (int s = 0; s <= steps; ++s) {
      const double t = double(s) / steps;
      const int i = int(std::lround(a.x() + t * (b.x() - a.x()))), j = int(std::lround(a.y() + t * (b.y() - a.y())));
      if (!Free(i, j)) return false;
    }
    return true;
  }
  // Nearest free cell (breadth-first rings); returns false when there is none.
  bool Snap(Eigen::Vector2i* c) const {
    for (int r = 0; r < std::max(nx, ny); ++r) {
      double best = 1e18;
      Eigen::Vector2i found(-1, -1);
      for (int dj = -r; dj <= r; ++dj) {
        for (int di = -r; di <= r; ++di) {
          if (std::max(std::abs(di), std::abs(dj)) != r || !Free(c->x() + di, c->y() + dj)) continue;
          const double d = di * di + dj * dj;
          if (d < best) best = d, found = {c->x() + di, c->y() + dj};
        }
      }
      if (found.x() >= 0) {
        *c = found;
        return true;
      }
    }
    return false;
  }
  // A* over 8-connected free cells; empty when unreachable.
  std::vector<Eigen::Vector2i> Route(const Eigen::Vector2i& a, const Eigen::Vector2i& b) const {
    const int n = nx * ny;
    std::vector<float> cost(n, std::numeric_limits<float>::infinity());
    std::vector<int> parent(n, -1);
    using Entry = std::pair<float, int>;
    std::priority_queue<Entry, std::vector<Entry>, std::greater<>> open;
    auto h = [&](int k) { return float(std::hypot(k % nx - b.x(), k / nx - b.y())); };
    const int start = a.y() * nx + a.x(), goal = b.y() * nx + b.x();
    cost[start] = 0;
    open.push({h(start), start});
    while (!open.empty()) {
      const auto [f, k] = open.top();
      open.pop();
      if (k == goal) break;
      if (f > cost[k] + h(k) + 1e-3f) continue;
      const int i = k % nx, j = k / nx;
      for (int dj = -1; dj <= 1; ++dj) {
        for (int di = -1; di <= 1; ++di) {
          if ((di == 0 && dj == 0) || !Free(i + di, j + dj)) continue;
          const int q = (j + dj) * nx + i + di;
          const float c = cost[k] + ((di != 0 && dj != 0) ? 1.41421356f : 1.0f);
          if (c < cost[q]) {
            cost[q] = c;
            parent[q] = k;
            open.push({c + h(q), q});
          }
        }
      }
    }
    std::vector<Eigen::Vector2i> path;
    if (!std::isfinite(cost[goal])) return path;
    for (int k = goal; k != -1; k = parent[k]) path.emplace_back(k % nx, k / nx);
    std::reverse(path.begin(), path.end());
    return path;
  }
};

}  // namespace

void OrbitOptions::Check() const {
  MAVIS_CHECK_INPUT(distance >= 0, "orbit options: distance must be >= 0 (0 = automatic), got {}", distance);
  MAVIS_CHECK_INPUT(height_min == 0 || height_max == 0 || height_min <= height_max,
                    "orbit options: height_min {} above height_max {}", height_min, height_max);
  MAVIS_CHECK_INPUT(vertical_overlap >= 0 && vertical_overlap < 1, "orbit options: vertical_overlap must be in [0, 1), got {}",
                    vertical_overlap);
  MAVIS_CHECK_INPUT(speed > 0 && speed <= 10, "orbit options: speed must be in (0, 10] m/s, got {}", speed);
  MAVIS_CHECK_INPUT(min_clearance >= 0, "orbit options: min_clearance must be >= 0, got {}", min_clearance);
}

void SurveyPathOptions::Check() const {
  MAVIS_CHECK_INPUT(leg_spacing > 0.2, "survey path: leg_spacing must exceed 0.2 m, got {}", leg_spacing);
  MAVIS_CHECK_INPUT(margin >= 0.1, "survey path: margin must be at least 0.1 m, got {}", margin);
  MAVIS_CHECK_INPUT(grid >= 0.05 && grid <= 2, "survey path: grid must be in [0.05, 2] m, got {}", grid);
}

Trajectory OrbitPath(const Site& site, const SiteRaycaster& raycaster, const Camera& camera, const OrbitOptions& options) {
  options.Check();
  const SiteInstance& instance = FindInstance(site, options.instance);
  const Eigen::Vector3d lo = instance.bbox_min, hi = instance.bbox_max;
  const Eigen::Vector2d centre = 0.5 * (lo + hi).head<2>();
  const double half = 0.5 * std::max(hi.x() - lo.x(), hi.y() - lo.y());
  const double tan_h = camera.width / (2.0 * camera.fx()), tan_v = camera.height / (2.0 * camera.fy());
  const double distance = options.distance > 0 ? options.distance : std::clamp(2 * half / tan_h, 1.5, 4.0);
  const double radius = half + distance;
  const double top = std::min(hi.z(), site.bounds_max.z());
  const double z0 = options.height_min == 0 ? lo.z() + 0.8 : options.height_min;
  const double z1 = options.height_max == 0 ? std::max(z0, top - 0.8) : options.height_max;
  const double pitch = std::max(0.05, 2 * distance * tan_v * (1 - options.vertical_overlap));
  const double turns = std::max(1.0, std::ceil((z1 - z0) / pitch));
  const double length = std::hypot(2 * M_PI * radius * turns, z1 - z0);
  const double duration = length / options.speed;
  constexpr double kDt = 0.05;
  const int steps = std::max(2, int(std::ceil(duration / kDt)));
  std::vector<double> times;
  std::vector<Rigid3d> poses;
  for (int k = 0; k <= steps; ++k) {
    const double s = double(k) / steps;
    const double angle = 2 * M_PI * turns * s;
    const Eigen::Vector3d eye(centre.x() + radius * std::cos(angle), centre.y() + radius * std::sin(angle),
                              z0 + s * (z1 - z0));
    const double clearance = raycaster.Clearance(eye, options.min_clearance + 1.0);
    MAVIS_CHECK_INPUT(clearance >= options.min_clearance,
                      "orbit of instance {} at distance {:.2f} m passes {:.2f} m from a surface at ({:.2f}, {:.2f}, "
                      "{:.2f}) (min_clearance {} m): choose another --distance or height band",
                      options.instance, distance, clearance, eye.x(), eye.y(), eye.z(), options.min_clearance);
    times.push_back(s * duration);
    poses.push_back(LevelLookAt(eye, Eigen::Vector3d(centre.x(), centre.y(), eye.z())));
  }
  spdlog::debug("orbit of instance {}: radius {:.2f} m, z {:.2f}..{:.2f} m, {} turns, {:.1f} s", options.instance, radius,
                z0, z1, turns, duration);
  return Trajectory(std::move(times), std::move(poses));
}

std::vector<Eigen::Vector3d> SurveyWaypoints(const Site& site, const SiteRaycaster& raycaster,
                                             const SurveyPathOptions& options) {
  options.Check();
  const Eigen::Vector3d lo = site.bounds_min, hi = site.bounds_max;
  MAVIS_CHECK_INPUT((hi - lo).minCoeff() > 2 * options.margin, "survey path: the site ({:.1f} x {:.1f} x {:.1f} m) is "
                    "smaller than twice the margin {} m", hi.x() - lo.x(), hi.y() - lo.y(), hi.z() - lo.z(), options.margin);
  const double z = options.height == 0 ? 0.5 * (lo.z() + hi.z()) : options.height;
  ClearanceGrid grid;
  grid.cell = options.grid;
  grid.origin = lo.head<2>();
  grid.nx = std::max(1, int(std::floor((hi.x() - lo.x()) / grid.cell)));
  grid.ny = std::max(1, int(std::floor((hi.y() - lo.y()) / grid.cell)));
  grid.free.assign(std::size_t(grid.nx) * grid.ny, 0);
  ParallelFor(grid.free.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t k = begin; k < end; ++k) {
      const Eigen::Vector2d c = grid.Centre(int(k % grid.nx), int(k / grid.nx));
      const bool inside = c.x() > lo.x() + options.margin && c.x() < hi.x() - options.margin &&
                          c.y() > lo.y() + options.margin && c.y() < hi.y() - options.margin;
      grid.free[k] = inside && raycaster.Clearance({c.x(), c.y(), z}, options.margin + 0.5) >= options.margin;
    }
  }, 256);
  MAVIS_CHECK_INPUT(std::any_of(grid.free.begin(), grid.free.end(), [](std::uint8_t f) { return f != 0; }),
                    "survey path: no free space at height {:.2f} m with margin {} m", z, options.margin);
  // Legs along the long axis.
  const bool along_x = hi.x() - lo.x() >= hi.y() - lo.y();
  const int a = along_x ? 0 : 1, b = 1 - a;
  const double across = hi[b] - lo[b] - 2 * options.margin;
  const int legs = std::max(1, int(std::round(across / options.leg_spacing)) + 1);
  std::vector<Eigen::Vector2i> targets;
  for (int k = 0; k < legs; ++k) {
    const double offset = lo[b] + options.margin + (legs == 1 ? across / 2 : across * k / (legs - 1));
    Eigen::Vector2d p0, p1;
    p0[a] = lo[a] + options.margin, p0[b] = offset;
    p1[a] = hi[a] - options.margin, p1[b] = offset;
    if (k % 2 == 1) std::swap(p0, p1);
    for (const Eigen::Vector2d& p : {p0, p1}) {
      Eigen::Vector2i c = grid.CellOf(p);
      if (grid.Snap(&c)) targets.push_back(c);
    }
  }
  std::vector<Eigen::Vector2i> cells;
  std::vector<bool> is_target;  // leg ends must stay in the path
  for (const Eigen::Vector2i& t : targets) {
    if (cells.empty()) {
      cells.push_back(t);
      is_target.push_back(true);
      continue;
    }
    const std::vector<Eigen::Vector2i> route = grid.Route(cells.back(), t);
    if (route.empty()) {
      spdlog::warn("survey path: no route to ({:.1f}, {:.1f}); skipping that leg end", grid.Centre(t.x(), t.y()).x(),
                   grid.Centre(t.x(), t.y()).y());
      continue;
    }
    cells.insert(cells.end(), route.begin() + 1, route.end());
    is_target.resize(cells.size(), false);
    is_target.back() = true;
  }
  // Line-of-sight shortcuts keep only the corners.
  std::vector<Eigen::Vector3d> waypoints;
  auto emit = [&](const Eigen::Vector2i& c) {
    const Eigen::Vector2d p = grid.Centre(c.x(), c.y());
    waypoints.emplace_back(p.x(), p.y(), z);
  };
  std::size_t anchor = 0;
  emit(cells[0]);
  for (std::size_t j = 1; j + 1 < cells.size(); ++j) {
    if (is_target[j]) {
      anchor = j;
      emit(cells[j]);
    } else if (!grid.LineFree(cells[anchor], cells[j + 1])) {
      anchor = j;
      emit(cells[j]);
    }
  }
  if (cells.size() > 1) emit(cells.back());
  return waypoints;
}

}  // namespace mavis
