#include "flight/planning/exploration.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"

namespace mavis {
namespace {

double ColumnRadius(const SiteInstance& c) {
  return c.round ? 0.5 * c.size.x() : 0.5 * std::hypot(c.size.x(), c.size.y());
}

Eigen::Vector3d HorizontalNormal(const SiteInstance& wall) {
  Eigen::Vector3d n(wall.normal.x(), wall.normal.y(), 0.0);
  MAVIS_CHECK_INPUT(n.norm() > 1e-6, "exploration: wall {} has no horizontal normal", wall.id);
  return n.normalized();
}

// The free candidate nearest to a blocked waypoint (see ReplanOptions), false when none is.
bool RelocateWaypoint(const VoxelMap& map, const ScanPath& path, double z_lo, double z_hi,
                      const ReplanOptions& o, ScanWaypoint* w) {
  const double d = path.distance;
  if (d <= 0) return false;
  const Eigen::Vector3d view(std::cos(w->yaw), std::sin(w->yaw), 0.0), side(-view.y(), view.x(), 0.0);
  const double sw = o.max_shift * path.footprint.width, sh = o.max_shift * path.footprint.height;
  const int nw = static_cast<int>(sw / o.step), nh = static_cast<int>(sh / o.step);
  const int nf = static_cast<int>(o.max_farther * d / o.step), nc = static_cast<int>(o.max_closer * d / o.step);
  double best_cost = std::numeric_limits<double>::infinity();
  Eigen::Vector3d best = w->position;
  for (int a = -nf; a <= nc; ++a)
    for (int b = -nw; b <= nw; ++b)
      for (int c = -nh; c <= nh; ++c) {
        // Normalised offsets: a shift by the whole allowance costs 1 in every direction.
        const double ca = static_cast<double>(a) / std::max(a < 0 ? nf : nc, 1);
        const double cb = static_cast<double>(b) / std::max(nw, 1), cc = static_cast<double>(c) / std::max(nh, 1);
        const double cost = ca * ca + cb * cb + cc * cc;
        if (cost >= best_cost) continue;
        const Eigen::Vector3d p = w->position + o.step * (a * view + b * side + c * Eigen::Vector3d::UnitZ());
        if (p.z() < z_lo - 1e-9 || p.z() > z_hi + 1e-9 || map.Blocked(p)) continue;
        // One voxel of clearance, so legs between moved neighbours do not graze the inflation.
        bool roomy = true;
        for (int axis = 0; axis < 3 && roomy; ++axis)
          for (double sign : {-1.0, 1.0})
            roomy = roomy && !map.Blocked(Eigen::Vector3d(p + sign * map.resolution() * Eigen::Vector3d::Unit(axis)));
        if (!roomy) continue;
        // The view must not start into clutter: no occupied voxel on the first half of the axis.
        const double reach = 0.5 * (d - o.step * a);
        bool clear = true;
        for (double t = map.resolution(); t < reach && clear; t += 0.5 * map.resolution())
          clear = map.Get(Eigen::Vector3d(p + t * view)) != VoxelState::kOccupied;
        if (!clear) continue;
        best_cost = cost;
        best = p;
      }
  if (!std::isfinite(best_cost)) return false;
  w->position = best;
  return true;
}

}  // namespace

void ExplorationOptions::Check() const {
  MAVIS_CHECK_INPUT(tau > 0 && tau <= 1, "exploration: tau must be in (0, 1], got {}", tau);
  MAVIS_CHECK_INPUT(margin >= 0, "exploration: margin must be >= 0, got {}", margin);
  MAVIS_CHECK_INPUT(column_goals >= 1 && wall_goals >= 1, "exploration: column_goals and wall_goals must be >= 1");
  MAVIS_CHECK_INPUT(max_range > 0, "exploration: max_range must be positive, got {}", max_range);
  MAVIS_CHECK_INPUT(!height_fractions.empty(), "exploration: height_fractions must not be empty");
  for (double f : height_fractions)
    MAVIS_CHECK_INPUT(f >= 0 && f <= 1, "exploration: height_fractions must lie in [0, 1], got {}", f);
}

Eigen::AlignedBox3d ExplorationRegion(const SiteInstance& instance, double distance, double h_min, double h_max,
                                      const ExplorationOptions& options) {
  Eigen::AlignedBox3d box;
  if (instance.label == Label::kWall) {
    const Eigen::Vector3d n = HorizontalNormal(instance), u(-n.y(), n.x(), 0.0);
    const Eigen::Vector3d front = instance.centre + 0.5 * instance.size.y() * n;
    for (double s : {-0.5, 0.5})
      for (double d : {0.0, distance + options.margin}) box.extend(front + s * instance.size.x() * u + d * n);
  } else {
    const double r = ColumnRadius(instance) + distance + options.margin;
    box.extend(instance.centre - Eigen::Vector3d(r, r, 0));
    box.extend(instance.centre + Eigen::Vector3d(r, r, 0));
  }
  box.min().z() = h_min;
  box.max().z() = h_max;
  return box;
}

double ExplorationRate(const VoxelMap& task_map, const Eigen::AlignedBox3d& region) {
  const std::size_t total = task_map.CountInBox(region);
  return total ? static_cast<double>(task_map.CountKnown(region)) / total : 1.0;
}

std::vector<Eigen::Vector3d> ExplorationGoals(const SiteInstance& instance, double distance, double h_min,
                                              double h_max, int attempt, const ExplorationOptions& options) {
  options.Check();
  const double f = options.height_fractions[attempt % options.height_fractions.size()];
  const double z = h_min + f * (h_max - h_min);
  std::vector<Eigen::Vector3d> goals;
  if (instance.label == Label::kWall) {
    const Eigen::Vector3d n = HorizontalNormal(instance), u(-n.y(), n.x(), 0.0);
    const Eigen::Vector3d front = instance.centre + (0.5 * instance.size.y() + distance + options.margin) * n;
    for (int k = 0; k < options.wall_goals; ++k) {
      const double s = options.wall_goals == 1 ? 0.0 : (k / (options.wall_goals - 1.0) - 0.5) * 0.8 * instance.size.x();
      Eigen::Vector3d g = front + s * u;
      g.z() = z;
      goals.push_back(g);
    }
  } else {
    const double r = ColumnRadius(instance) + distance;
    // Rotate successive attempts by half a step so new bearings are seen.
    const double offset = (attempt % 2) * M_PI / options.column_goals;
    for (int k = 0; k < options.column_goals; ++k) {
      const double a = 2 * M_PI * k / options.column_goals + offset;
      goals.emplace_back(instance.centre.x() + r * std::cos(a), instance.centre.y() + r * std::sin(a), z);
    }
  }
  return goals;
}

void UpdateTaskMap(VoxelMap* task_map, const Eigen::Vector3d& origin, const std::vector<Eigen::Vector3d>& returns,
                   const ExplorationOptions& options) {
  for (const Eigen::Vector3d& p : returns) {
    const Eigen::Vector3d ray = p - origin;
    const double range = ray.norm();
    if (range < 1e-6) continue;
    if (range > options.max_range) task_map->InsertRay(origin, origin + ray * (options.max_range / range), false);
    else task_map->InsertRay(origin, p, true);
  }
}

void ReplanOptions::Check() const {
  MAVIS_CHECK_INPUT(max_shift >= 0 && max_shift <= 1, "check&replan: max_shift must be in [0, 1], got {}", max_shift);
  MAVIS_CHECK_INPUT(max_farther >= 0 && max_closer >= 0 && max_closer < 1,
                    "check&replan: need max_farther >= 0 and 0 <= max_closer < 1, got {} and {}", max_farther,
                    max_closer);
  MAVIS_CHECK_INPUT(step > 0, "check&replan: step must be positive, got {}", step);
}

bool CheckAndReplan(const VoxelMap& map, ScanPath* path, AStar* astar, const ReplanOptions& options, int* moved,
                    int* dropped) {
  options.Check();
  double z_lo = std::numeric_limits<double>::infinity(), z_hi = -z_lo;
  for (const ScanWaypoint& w : path->waypoints) {
    z_lo = std::min(z_lo, w.position.z());
    z_hi = std::max(z_hi, w.position.z());
  }
  int n_moved = 0, n_dropped = 0;
  std::vector<ScanWaypoint> kept;
  for (ScanWaypoint w : path->waypoints) {
    if (!map.Blocked(w.position)) {
      kept.push_back(w);
    } else if (RelocateWaypoint(map, *path, z_lo, z_hi, options, &w)) {
      kept.push_back(w);
      ++n_moved;
    } else {
      ++n_dropped;
    }
  }
  if (moved) *moved = n_moved;
  if (dropped) *dropped = n_dropped;
  if (kept.empty()) {
    path->waypoints.clear();
    return false;
  }
  std::vector<ScanWaypoint> out{kept.front()};
  bool ok = true;
  for (std::size_t i = 1; i < kept.size(); ++i) {
    if (map.SegmentBlocked(kept[i - 1].position, kept[i].position)) {
      const AStarResult detour = astar->Search(map, kept[i - 1].position, kept[i].position);
      if (!detour.found) {
        ok = false;
      } else {
        const std::vector<Eigen::Vector3d> shortcut = ShortcutPath(map, detour.path);
        for (std::size_t k = 1; k + 1 < shortcut.size(); ++k) out.push_back({shortcut[k], kept[i - 1].yaw});
      }
    }
    out.push_back(kept[i]);
  }
  path->waypoints = std::move(out);
  return ok;
}

}  // namespace mavis
