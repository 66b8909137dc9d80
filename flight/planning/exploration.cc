#include "flight/planning/exploration.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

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

// Free with one voxel of clearance along each axis, so legs to and from `p` do not graze the inflation.
bool Roomy(const VoxelMap& map, const Eigen::Vector3d& p) {
  if (map.Blocked(p)) return false;
  for (int axis = 0; axis < 3; ++axis)
    for (double sign : {-1.0, 1.0})
      if (map.Blocked(Eigen::Vector3d(p + sign * map.resolution() * Eigen::Vector3d::Unit(axis)))) return false;
  return true;
}

// Reachable from the path: a straight free line to one of the `k` anchors nearest to `p` (a free voxel
// behind a wall, outside the building or in a closed pocket is not; no anchors: not checked).
bool LinkedToPath(const VoxelMap& map, const Eigen::Vector3d& p, const std::vector<Eigen::Vector3d>& anchors,
                  std::size_t k = 3) {
  if (anchors.empty()) return true;
  std::vector<std::pair<double, std::size_t>> near;
  for (std::size_t i = 0; i < anchors.size(); ++i) near.emplace_back((anchors[i] - p).squaredNorm(), i);
  k = std::min(k, near.size());
  std::partial_sort(near.begin(), near.begin() + k, near.end());
  for (std::size_t i = 0; i < k; ++i)
    if (!map.SegmentBlocked(p, anchors[near[i].second])) return true;
  return false;
}

// The free candidate nearest to a blocked waypoint (see ReplanOptions) that is linked to the path's free
// waypoints (`anchors`), false when none is.
bool RelocateWaypoint(const VoxelMap& map, const ScanPath& path, double z_lo, double z_hi,
                      const std::vector<Eigen::Vector3d>& anchors, const ReplanOptions& o, ScanWaypoint* w) {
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
        if (p.z() < z_lo - 1e-9 || p.z() > z_hi + 1e-9 || !Roomy(map, p)) continue;
        // The view must not start into clutter: no occupied voxel on the first half of the axis.
        const double reach = 0.5 * (d - o.step * a);
        bool clear = true;
        for (double t = map.resolution(); t < reach && clear; t += 0.5 * map.resolution())
          clear = map.Get(Eigen::Vector3d(p + t * view)) != VoxelState::kOccupied;
        if (!clear || !LinkedToPath(map, p, anchors)) continue;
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
  std::vector<Eigen::Vector3d> anchors;
  for (const ScanWaypoint& w : path->waypoints)
    if (Roomy(map, w.position)) anchors.push_back(w.position);
  int n_moved = 0, n_dropped = 0;
  std::vector<ScanWaypoint> kept;
  for (ScanWaypoint w : path->waypoints) {
    if (Roomy(map, w.position)) {
      kept.push_back(w);
    } else if (RelocateWaypoint(map, *path, z_lo, z_hi, anchors, options, &w)) {
      kept.push_back(w);
      ++n_moved;
    } else if (!map.Blocked(w.position)) {
      kept.push_back(w);  // free but tight, and no roomier place nearby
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

void HiddenViewOptions::Check() const {
  MAVIS_CHECK_INPUT(cell > 0 && step > 0 && leg_step > 0, "hidden views: cell, step and leg_step must be positive");
  MAVIS_CHECK_INPUT(min_depth > 0 && max_depth > min_depth && seen_depth > 0,
                    "hidden views: need 0 < min_depth < max_depth and seen_depth > 0, got {}, {} and {}", min_depth,
                    max_depth, seen_depth);
  MAVIS_CHECK_INPUT(fov_share > 0 && fov_share <= 1, "hidden views: fov_share must be in (0, 1], got {}", fov_share);
  MAVIS_CHECK_INPUT(min_gain >= 1 && max_views >= 0, "hidden views: need min_gain >= 1 and max_views >= 0");
}

int AddHiddenViews(const VoxelMap& map, const SiteInstance& wall, const std::vector<Eigen::Vector3d>& points,
                   const CameraFov& fov, double h_min, double h_max, ScanPath* path, const HiddenViewOptions& o,
                   int* hidden, int* recovered) {
  o.Check();
  if (hidden) *hidden = 0;
  if (recovered) *recovered = 0;
  const double d = path->distance;
  if (points.empty() || path->waypoints.empty() || d <= 0 || o.max_views == 0) return 0;
  const Eigen::Vector3d n = HorizontalNormal(wall), u(-n.y(), n.x(), 0.0);
  const double yaw = std::atan2(-n.y(), -n.x());
  const double tx_full = std::tan(0.5 * fov.theta_x), ty_full = std::tan(0.5 * fov.theta_y);
  const double tx = o.fov_share * tx_full, ty = o.fov_share * ty_full;
  const double r = map.resolution();
  // Front-face samples, one per cell of (u, z).
  double front = -std::numeric_limits<double>::infinity();
  for (const Eigen::Vector3d& p : points) front = std::max(front, n.dot(p));
  std::map<std::pair<long, long>, Eigen::Vector3d> cells;
  for (const Eigen::Vector3d& p : points)
    if (n.dot(p) > front - 0.5 * r)
      cells.emplace(std::make_pair(std::lround(u.dot(p) / o.cell), std::lround(p.z() / o.cell)), p);
  // Level camera at `c` facing −n sees `s`: in the field of view, within the depth limit, no occupied voxel
  // on the ray short of the last voxel before the face (the grid is not aligned with the face, so the wall's
  // voxels reach up to one voxel in front of it).
  // The path's own views count with the fly stage's limits (whole image, seen_depth·D), new ones must see
  // with a margin (fov_share, max_depth·D).
  const double max_depth = o.max_depth * d;
  auto sees = [&](const Eigen::Vector3d& c, const Eigen::Vector3d& s, bool strict) {
    const Eigen::Vector3d v = s - c;
    const double depth = -n.dot(v), ax = strict ? tx : tx_full, ay = strict ? ty : ty_full;
    if (depth < 0.05 || depth > (strict ? max_depth : o.seen_depth * d) || std::abs(u.dot(v)) > ax * depth ||
        std::abs(v.z()) > ay * depth)
      return false;
    const double length = v.norm();
    const int steps = static_cast<int>(std::ceil(length / (0.5 * r)));
    for (int i = 1; i < steps; ++i) {
      const Eigen::Vector3d q = c + v * (static_cast<double>(i) / steps);
      if (n.dot(q) - front < 1.05 * r) break;  // voxels this close may hold the face itself
      if (map.Get(q) == VoxelState::kOccupied) return false;
    }
    return true;
  };
  // The path's views: waypoints and points along its legs.
  std::vector<Eigen::Vector3d> views;
  for (std::size_t i = 0; i < path->waypoints.size(); ++i) {
    const Eigen::Vector3d& a = path->waypoints[i].position;
    views.push_back(a);
    if (i + 1 == path->waypoints.size()) break;
    const Eigen::Vector3d& b = path->waypoints[i + 1].position;
    const int k = static_cast<int>((b - a).norm() / o.leg_step);
    for (int j = 1; j <= k; ++j) views.push_back(a + (b - a) * (static_cast<double>(j) / (k + 1)));
  }
  std::vector<Eigen::Vector3d> unseen;
  for (const auto& [key, s] : cells) {
    bool seen = false;
    for (const Eigen::Vector3d& c : views)
      if (sees(c, s, false)) { seen = true; break; }
    if (!seen) unseen.push_back(s);
  }
  if (hidden) *hidden = static_cast<int>(unseen.size());
  if (unseen.empty()) return 0;
  std::vector<Eigen::Vector3d> anchors;
  for (const ScanWaypoint& w : path->waypoints) anchors.push_back(w.position);
  // Candidates on a lattice in front of the wall over the unseen samples' extent, with what each sees.
  double u_lo = std::numeric_limits<double>::infinity(), u_hi = -u_lo;
  for (const Eigen::Vector3d& s : unseen) u_lo = std::min(u_lo, u.dot(s)), u_hi = std::max(u_hi, u.dot(s));
  const double reach = tx * max_depth;
  std::vector<Eigen::Vector3d> candidates;
  std::vector<std::vector<int>> covers;
  for (double a = o.min_depth * d; a <= max_depth + 1e-9; a += o.step)
    for (double b = u_lo - reach; b <= u_hi + reach + 1e-9; b += o.step)
      for (double z = h_min; z <= h_max + 1e-9; z += o.step) {
        const Eigen::Vector3d c = (front + a) * n + b * u + z * Eigen::Vector3d::UnitZ();
        std::vector<int> seen;
        for (int i = 0; i < static_cast<int>(unseen.size()); ++i)
          if (sees(c, unseen[i], true)) seen.push_back(i);
        if (static_cast<int>(seen.size()) < o.min_gain || !Roomy(map, c) || !LinkedToPath(map, c, anchors)) continue;
        candidates.push_back(c);
        covers.push_back(std::move(seen));
      }
  // Greedy set cover; ties go to the candidate nearest the nominal distance D.
  std::vector<bool> covered(unseen.size(), false);
  int added = 0, n_recovered = 0;
  while (added < o.max_views) {
    int best = -1, best_gain = o.min_gain - 1;
    double best_off = std::numeric_limits<double>::infinity();
    for (int k = 0; k < static_cast<int>(candidates.size()); ++k) {
      int gain = 0;
      for (int i : covers[k]) gain += !covered[i];
      const double off = std::abs(n.dot(candidates[k]) - front - d);
      if (gain > best_gain || (gain == best_gain && best >= 0 && off < best_off)) {
        best = k, best_gain = gain, best_off = off;
      }
    }
    if (best < 0) break;
    for (int i : covers[best]) covered[i] = true;
    n_recovered += best_gain;
    // Cheapest insertion: before the first waypoint, between two, or after the last.
    std::vector<ScanWaypoint>& w = path->waypoints;
    const Eigen::Vector3d& c = candidates[best];
    std::size_t at = 0;
    double cost = (c - w.front().position).norm();
    for (std::size_t i = 0; i + 1 < w.size(); ++i) {
      const double extra = (c - w[i].position).norm() + (w[i + 1].position - c).norm() -
                           (w[i + 1].position - w[i].position).norm();
      if (extra < cost) cost = extra, at = i + 1;
    }
    if ((c - w.back().position).norm() < cost) at = w.size();
    w.insert(w.begin() + static_cast<std::ptrdiff_t>(at), ScanWaypoint{c, yaw});
    ++added;
  }
  if (recovered) *recovered = n_recovered;
  return added;
}

}  // namespace mavis
