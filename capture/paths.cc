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
  std::vector<int> component;  // connected region of each free cell (8-connected), -1 when blocked

  bool Free(int i, int j) const { return i >= 0 && j >= 0 && i < nx && j < ny && free[j * nx + i]; }
  // Labels the connected free regions; returns the label of the largest.
  int LabelComponents() {
    component.assign(free.size(), -1);
    std::vector<std::size_t> sizes;
    std::vector<int> stack;
    for (int start = 0; start < nx * ny; ++start) {
      if (!free[start] || component[start] >= 0) continue;
      const int label = static_cast<int>(sizes.size());
      sizes.push_back(0);
      component[start] = label;
      stack.push_back(start);
      while (!stack.empty()) {
        const int k = stack.back();
        stack.pop_back();
        ++sizes[label];
        for (int dj = -1; dj <= 1; ++dj) {
          for (int di = -1; di <= 1; ++di) {
            const int i = k % nx + di, j = k / nx + dj;
            if (Free(i, j) && component[j * nx + i] < 0) {
              component[j * nx + i] = label;
              stack.push_back(j * nx + i);
            }
          }
        }
      }
    }
    return static_cast<int>(std::max_element(sizes.begin(), sizes.end()) - sizes.begin());
  }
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
  // Nearest free cell of region `region` (breadth-first rings); returns false when there is none.
  bool Snap(Eigen::Vector2i* c, int region) const {
    for (int r = 0; r < std::max(nx, ny); ++r) {
      double best = 1e18;
      Eigen::Vector2i found(-1, -1);
      for (int dj = -r; dj <= r; ++dj) {
        for (int di = -r; di <= r; ++di) {
          if (std::max(std::abs(di), std::abs(dj)) != r || !Free(c->x() + di, c->y() + dj) ||
              component[(c->y() + dj) * nx + c->x() + di] != region) {
            continue;
          }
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
  // First cell of region `region` walking from `c` along `step` (within 2 cells across), so a
  // blocked leg end moves along its leg; else the nearest cell of the region.
  bool SnapAlong(Eigen::Vector2i* c, const Eigen::Vector2i& step, int region) const {
    const Eigen::Vector2i side(step.y(), step.x());
    for (Eigen::Vector2i p = *c; p.x() >= 0 && p.y() >= 0 && p.x() < nx && p.y() < ny; p += step) {
      for (int o : {0, 1, -1, 2, -2}) {
        const Eigen::Vector2i q = p + o * side;
        if (Free(q.x(), q.y()) && component[q.y() * nx + q.x()] == region) {
          *c = q;
          return true;
        }
      }
    }
    return Snap(c, region);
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
  MAVIS_CHECK_INPUT(min_distance_share > 0 && min_distance_share <= 1,
                    "orbit options: min_distance_share must be in (0, 1], got {}", min_distance_share);
  MAVIS_CHECK_INPUT(min_arc_deg > 0 && min_arc_deg <= 360, "orbit options: min_arc_deg must be in (0, 360], got {}",
                    min_arc_deg);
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
  const double top = std::min(hi.z(), site.bounds_max.z());
  const double z0 = options.height_min == 0 ? lo.z() + 0.8 : options.height_min;
  const double z_top = options.height_max == 0 ? std::max(z0, top - 0.8) : options.height_max;

  // Where the orbit is blocked (a wall, clutter, the outside of the hall): free angles (1° steps)
  // at a radius, checked at heights across the band [z0, z1]. First choice the full circle at
  // the requested distance, then a full circle closer (down to min_distance_share of it), then
  // the widest free arc, swept back and forth; when none works (e.g. a roof beam over the top
  // of the band), the band's top comes down 0.5 m at a time.
  constexpr int kAngles = 360;
  auto free_angles = [&](double radius, double z1) {
    const int heights = std::max(2, int(std::ceil((z1 - z0) / 0.5)) + 1);
    std::vector<std::uint8_t> free(kAngles, 1);
    ParallelFor(kAngles, [&](std::size_t begin, std::size_t end) {
      for (std::size_t a = begin; a < end; ++a) {
        const double angle = 2 * M_PI * a / kAngles;
        const Eigen::Vector2d xy = centre + radius * Eigen::Vector2d(std::cos(angle), std::sin(angle));
        // Outside the hall the probe sees nothing: not free.
        free[a] = (xy.array() > site.bounds_min.head<2>().array() + options.min_clearance).all() &&
                  (xy.array() < site.bounds_max.head<2>().array() - options.min_clearance).all();
        for (int k = 0; k < heights && free[a]; ++k) {
          const Eigen::Vector3d eye(xy.x(), xy.y(), z0 + (z1 - z0) * k / (heights - 1));
          // A margin over min_clearance: the path between the probed angles stays clear too.
          free[a] = raycaster.Clearance(eye, options.min_clearance + 1.0) >= options.min_clearance + 0.05;
        }
      }
    }, 8);
    return free;
  };
  // Widest run of free angles, cyclic: (first angle index, length in steps).
  auto widest_arc = [&](const std::vector<std::uint8_t>& free) {
    std::pair<int, int> best{0, 0};
    for (int a = 0; a < kAngles; ++a) {
      if (!free[a] || free[(a + kAngles - 1) % kAngles]) continue;  // start of a run
      int n = 0;
      while (n < kAngles && free[(a + n) % kAngles]) ++n;
      if (n > best.second) best = {a, n};
    }
    return best;
  };
  auto all_free = [](const std::vector<std::uint8_t>& free) { return std::find(free.begin(), free.end(), 0) == free.end(); };
  // Candidates per band top, scored by the surface they cover (degrees x band height); the full
  // circle at the requested distance over the whole band wins outright.
  double radius = half + distance, z1 = z_top;
  double arc_start = 0.0, arc = 2 * M_PI;  // radians
  double widest_deg = 0.0, best_score = 0.0;
  bool planned = false;
  for (double top_z = z_top; top_z >= z0 - 1e-9; top_z -= 0.5) {
    const double band = top_z - z0 + 0.5;
    if (360.0 * band <= best_score) break;  // nothing lower can beat it
    auto take = [&](double r, double start, double width) {
      const double score = width * 180 / M_PI * band;
      if (score <= best_score) return;
      best_score = score, radius = r, arc_start = start, arc = width, z1 = top_z, planned = true;
    };
    const std::vector<std::uint8_t> free = free_angles(half + distance, top_z);
    if (all_free(free)) {
      take(half + distance, 0.0, 2 * M_PI);
      break;
    }
    bool circle = false;
    for (double d = distance - 0.1; d >= options.min_distance_share * distance - 1e-9 && !circle; d -= 0.1) {
      if (all_free(free_angles(half + d, top_z))) take(half + d, 0.0, 2 * M_PI), circle = true;
    }
    if (circle) break;
    // Trim a degree at each end so the turn-around stays inside the probed free run.
    const auto [first_free, free_steps] = widest_arc(free);
    const int steps = std::max(0, free_steps - 2);
    widest_deg = std::max(widest_deg, steps * 360.0 / kAngles);
    if (steps * 360.0 / kAngles >= options.min_arc_deg) {
      take(half + distance, 2 * M_PI * (first_free + 1) / kAngles, 2 * M_PI * steps / kAngles);
    }
  }
  MAVIS_CHECK_INPUT(planned,
                    "orbit of instance {} at distance {:.2f} m: at most {:.0f}° of the circle is clear of surfaces at "
                    "any height band from {:.2f} m (min_clearance {} m, min_arc_deg {}): choose another --distance "
                    "or height band",
                    options.instance, distance, widest_deg, z0, options.min_clearance, options.min_arc_deg);
  if (radius < half + distance - 1e-9) {
    spdlog::warn("orbit of instance {}: blocked at distance {:.2f} m, circling at {:.2f} m instead", options.instance,
                 distance, radius - half);
  } else if (arc < 2 * M_PI - 1e-9) {
    spdlog::warn("orbit of instance {}: a full circle at {:.2f} m is blocked; sweeping the free {:.0f}° arc instead",
                 options.instance, distance, arc * 180 / M_PI);
  }
  if (z1 < z_top - 1e-9) {
    spdlog::warn("orbit of instance {}: blocked up at {:.2f} m; the orbit climbs to {:.2f} m only", options.instance,
                 z_top, z1);
  }
  const bool full_circle = arc >= 2 * M_PI - 1e-9;
  const double pitch = std::max(0.05, 2 * distance * tan_v * (1 - options.vertical_overlap));
  const double turns = std::max(1.0, std::ceil((z1 - z0) / pitch));
  // Dense samples of the path by a parameter; the circle is a helix, the arc a sweep there and
  // back per turn (cosine in angle, so it slows into each turn-around) while climbing.
  auto eye_at = [&](double s) {
    const double angle = full_circle ? 2 * M_PI * turns * s
                                     : arc_start + 0.5 * arc * (1 - std::cos(2 * M_PI * turns * s));
    return Eigen::Vector3d(centre.x() + radius * std::cos(angle), centre.y() + radius * std::sin(angle),
                           z0 + s * (z1 - z0));
  };
  constexpr int kSamplesPerTurn = 720;
  const int samples = int(turns) * kSamplesPerTurn;
  std::vector<double> arc_length(samples + 1, 0.0);
  for (int k = 1; k <= samples; ++k) {
    arc_length[k] = arc_length[k - 1] + (eye_at(double(k) / samples) - eye_at(double(k - 1) / samples)).norm();
  }
  const double duration = arc_length.back() / options.speed;
  constexpr double kDt = 0.05;
  const int steps = std::max(2, int(std::ceil(duration / kDt)));
  std::vector<double> times;
  std::vector<Rigid3d> poses;
  std::size_t j = 0;
  for (int k = 0; k <= steps; ++k) {
    // Constant speed: invert the arc length.
    const double target = arc_length.back() * k / steps;
    while (j + 1 < arc_length.size() && arc_length[j + 1] < target) ++j;
    const double span = j + 1 < arc_length.size() ? arc_length[j + 1] - arc_length[j] : 0.0;
    const double s = (j + (span > 0 ? std::clamp((target - arc_length[j]) / span, 0.0, 1.0) : 0.0)) / samples;
    const Eigen::Vector3d eye = eye_at(std::min(1.0, s));
    const double clearance = raycaster.Clearance(eye, options.min_clearance + 1.0);
    MAVIS_CHECK_INPUT(clearance >= options.min_clearance,
                      "orbit of instance {} at distance {:.2f} m passes {:.2f} m from a surface at ({:.2f}, {:.2f}, "
                      "{:.2f}) (min_clearance {} m): choose another --distance or height band",
                      options.instance, radius - half, clearance, eye.x(), eye.y(), eye.z(), options.min_clearance);
    times.push_back(duration * k / steps);
    poses.push_back(LevelLookAt(eye, Eigen::Vector3d(centre.x(), centre.y(), eye.z())));
  }
  spdlog::debug("orbit of instance {}: radius {:.2f} m, {:.0f}°, z {:.2f}..{:.2f} m, {} turns, {:.1f} s", options.instance,
                radius, arc * 180 / M_PI, z0, z1, turns, duration);
  return Trajectory(std::move(times), std::move(poses));
}

std::vector<Eigen::Vector3d> SurveyWaypoints(const Site& site, const SiteRaycaster& raycaster,
                                             const SurveyPathOptions& options, std::vector<Eigen::Vector3d>* skipped) {
  if (skipped != nullptr) skipped->clear();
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
  // Leg ends snap into the largest free region (the hall): a leg end in a closed room (the
  // paper plant room, its doors narrower than twice the margin) moves along its leg to the
  // room's outside instead of dropping the leg.
  const int hall = grid.LabelComponents();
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
    for (const auto& [p, towards] : {std::pair(p0, p1), std::pair(p1, p0)}) {
      Eigen::Vector2i c = grid.CellOf(p), step(0, 0);
      step[a] = towards[a] > p[a] ? 1 : -1;
      if (grid.SnapAlong(&c, step, hall)) targets.push_back(c);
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
      if (skipped != nullptr) skipped->push_back({grid.Centre(t.x(), t.y()).x(), grid.Centre(t.x(), t.y()).y(), z});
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
