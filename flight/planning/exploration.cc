#include "flight/planning/exploration.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <queue>
#include <tuple>

#include <spdlog/spdlog.h>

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
  MAVIS_CHECK_INPUT(!yaw_offsets_deg.empty(), "hidden views: yaw_offsets_deg must not be empty");
  for (double a : yaw_offsets_deg)
    MAVIS_CHECK_INPUT(std::abs(a) < 90, "hidden views: yaw_offsets_deg must lie in (-90, 90), got {}", a);
  MAVIS_CHECK_INPUT(direction_bin_deg > 0 && direction_bin_deg <= 10,
                    "hidden views: direction_bin_deg must be in (0, 10], got {}", direction_bin_deg);
  MAVIS_CHECK_INPUT(occluder_cell > 0 && occluder_radius >= 0,
                    "hidden views: need occluder_cell > 0 and occluder_radius >= 0, got {} and {}", occluder_cell,
                    occluder_radius);
}

namespace {

// Points in a slab in front of a wall on a fine bit grid in the wall's frame (u along the face, w out of
// the front face, z up); each point fills the cells whose centres lie within `radius` of it.
class SlabOccupancy {
 public:
  SlabOccupancy(const Eigen::Vector3d& n, const Eigen::Vector3d& u, double front, const Eigen::Vector3d& lo,
                const Eigen::Vector3d& hi, double cell, double radius, const std::vector<Eigen::Vector3d>& points)
      : n_(n), u_(u), front_(front), lo_(lo), cell_(cell) {
    for (int a = 0; a < 3; ++a) {
      dims_[a] = std::max(1L, static_cast<long>(std::ceil((hi[a] - lo[a]) / cell)));
      block_dims_[a] = (dims_[a] + kBlock - 1) / kBlock;
    }
    bits_.assign((dims_[0] * dims_[1] * dims_[2] + 63) / 64, 0);
    blocks_.assign(block_dims_[0] * block_dims_[1] * block_dims_[2], 0);
    const int reach = static_cast<int>(std::ceil(radius / cell));
    const double r2 = radius * radius;
    for (const Eigen::Vector3d& p : points) {
      const Eigen::Vector3d q = Local(p);
      long c[3];
      bool near = true;
      for (int a = 0; a < 3; ++a) {
        c[a] = static_cast<long>(std::floor((q[a] - lo_[a]) / cell));
        near = near && c[a] >= -reach && c[a] < dims_[a] + reach;
      }
      if (!near) continue;
      for (long i = c[0] - reach; i <= c[0] + reach; ++i)
        for (long j = c[1] - reach; j <= c[1] + reach; ++j)
          for (long k = c[2] - reach; k <= c[2] + reach; ++k) {
            if (i < 0 || j < 0 || k < 0 || i >= dims_[0] || j >= dims_[1] || k >= dims_[2]) continue;
            const Eigen::Vector3d centre = lo_ + cell * Eigen::Vector3d(i + 0.5, j + 0.5, k + 0.5);
            if ((centre - q).squaredNorm() > r2) continue;
            const long index = (k * dims_[1] + j) * dims_[0] + i;
            bits_[index >> 6] |= std::uint64_t{1} << (index & 63);
            blocks_[((k / kBlock) * block_dims_[1] + j / kBlock) * block_dims_[0] + i / kBlock] = 1;
          }
    }
  }

  Eigen::Vector3d Local(const Eigen::Vector3d& p) const { return {u_.dot(p), n_.dot(p) - front_, p.z()}; }

  // No filled cell on the segment from `s` (on the face) to `c`, skipping the first `skip` metres out of
  // the face (cells there hold the face itself).
  bool Clear(const Eigen::Vector3d& s, const Eigen::Vector3d& c, double skip) const {
    const Eigen::Vector3d a = Local(s);
    return FreeLength(a, Local(c) - a, skip) >= 1.0;
  }

  // The share of the segment from `a` along `v` (slab frame, v.y() > 0) that is free from its start
  // (after `skip`), marched from the face, where clutter is, a cell a step (filled balls are wider) and
  // across empty blocks at once. Outside the slab is free; a ray out of the face never comes back in.
  double FreeLength(const Eigen::Vector3d& a, const Eigen::Vector3d& v, double skip) const {
    if (v.y() <= 0) return 0.0;
    const double dt = cell_ / v.norm(), block = kBlock * cell_;
    double t = std::max(0.0, (skip - a.y()) / v.y());
    while (t < 1.0) {
      const Eigen::Vector3d q = a + t * v;
      long c[3];
      for (int k = 0; k < 3; ++k) {
        c[k] = static_cast<long>(std::floor((q[k] - lo_[k]) / cell_));
        if (c[k] < 0 || c[k] >= dims_[k]) return 1.0;
      }
      const long b[3] = {c[0] / kBlock, c[1] / kBlock, c[2] / kBlock};
      if (!blocks_[(b[2] * block_dims_[1] + b[1]) * block_dims_[0] + b[0]]) {
        double exit = std::numeric_limits<double>::infinity();
        for (int k = 0; k < 3; ++k)
          if (v[k] != 0) exit = std::min(exit, (lo_[k] + (b[k] + (v[k] > 0)) * block - a[k]) / v[k]);
        t = std::max(exit, t) + 1e-3 * dt;
        continue;
      }
      const long index = (c[2] * dims_[1] + c[1]) * dims_[0] + c[0];
      if ((bits_[index >> 6] >> (index & 63)) & 1) return t;
      t += dt;
    }
    return 1.0;
  }

 private:
  Eigen::Vector3d n_, u_;
  double front_;
  Eigen::Vector3d lo_;
  double cell_;
  static constexpr long kBlock = 8;  // cells per side of a block, for skipping empty space
  long dims_[3], block_dims_[3];
  std::vector<std::uint64_t> bits_;
  std::vector<std::uint8_t> blocks_;  // 1: some cell of the block is filled
};

// A level camera at a position with a yaw.
struct View {
  Eigen::Vector3d centre;
  double yaw;
};

}  // namespace

int AddHiddenViews(const VoxelMap& map, const SiteInstance& wall, const std::vector<Eigen::Vector3d>& points,
                   const std::vector<Eigen::Vector3d>& clutter, const CameraFov& fov, double h_min, double h_max,
                   ScanPath* path, const HiddenViewOptions& o, int* hidden, int* recovered) {
  o.Check();
  if (hidden) *hidden = 0;
  if (recovered) *recovered = 0;
  const double d = path->distance;
  if (points.empty() || path->waypoints.empty() || d <= 0 || o.max_views == 0) return 0;
  const Eigen::Vector3d n = HorizontalNormal(wall), u(-n.y(), n.x(), 0.0);
  const double facing = std::atan2(-n.y(), -n.x());
  const double tx_full = std::tan(0.5 * fov.theta_x), ty_full = std::tan(0.5 * fov.theta_y);
  const double tx = o.fov_share * tx_full, ty = o.fov_share * ty_full;
  const double r = map.resolution();
  const double front = WallFront(points, n);
  // Front-face samples, one per cell of (u, z).
  std::map<std::pair<long, long>, Eigen::Vector3d> cells;
  double u_lo = std::numeric_limits<double>::infinity(), u_hi = -u_lo, z_lo = u_lo, z_hi = -u_lo;
  for (const Eigen::Vector3d& p : points)
    if (std::abs(n.dot(p) - front) < 0.5 * r) {
      cells.emplace(std::make_pair(std::lround(u.dot(p) / o.cell), std::lround(p.z() / o.cell)), p);
      u_lo = std::min(u_lo, u.dot(p)), u_hi = std::max(u_hi, u.dot(p));
      z_lo = std::min(z_lo, p.z()), z_hi = std::max(z_hi, p.z());
    }
  // The slab the rays cross: the face out to the farthest view, along it as far as a turned view reaches.
  const double max_depth = o.max_depth * d, far = std::max(o.seen_depth, o.max_depth) * d;
  const double reach = far * std::sqrt(1 + tx_full * tx_full) + 0.5;  // the longest ray, sideways
  const double skip = o.occluder_radius + o.occluder_cell;  // out of the face: its own filled cells
  const SlabOccupancy slab(n, u, front, {u_lo - reach, 0.0, std::min(z_lo, h_min) - skip},
                           {u_hi + reach, far + 0.5, std::max(z_hi, h_max) + skip}, o.occluder_cell,
                           o.occluder_radius, clutter);
  // The camera of a path's own view sees `s` with the fly stage's limits: in the whole image, camera depth
  // ≤ seen_depth·D, the ray clear. (New views must see with a margin: fov_share, max_depth·D.)
  auto path_sees = [&](const View& view, const Eigen::Vector3d& s) {
    const Eigen::Vector3d v = s - view.centre;
    const double cy = std::cos(view.yaw), sy = std::sin(view.yaw);
    const double depth = cy * v.x() + sy * v.y(), side = -sy * v.x() + cy * v.y();
    if (depth < 0.05 || depth > o.seen_depth * d || std::abs(side) > tx_full * depth ||
        std::abs(v.z()) > ty_full * depth)
      return false;
    return slab.Clear(s, view.centre, skip);
  };
  // The path's views: waypoints, and points along each leg at the yaw of the waypoint it flies to.
  std::vector<View> views;
  for (std::size_t i = 0; i < path->waypoints.size(); ++i) {
    const ScanWaypoint& a = path->waypoints[i];
    views.push_back({a.position, a.yaw});
    if (i + 1 == path->waypoints.size()) break;
    const ScanWaypoint& b = path->waypoints[i + 1];
    const int k = static_cast<int>((b.position - a.position).norm() / o.leg_step);
    for (int j = 1; j <= k; ++j)
      views.push_back({a.position + (b.position - a.position) * (static_cast<double>(j) / (k + 1)), b.yaw});
  }
  std::vector<Eigen::Vector3d> unseen;
  for (const auto& [key, s] : cells) {
    bool seen = false;
    for (const View& view : views)
      if (path_sees(view, s)) {
        seen = true;
        break;
      }
    if (!seen) unseen.push_back(s);
  }
  if (hidden) *hidden = static_cast<int>(unseen.size());
  spdlog::debug("hidden views: wall {}: {} face samples, {} path views, {} unseen", wall.id, cells.size(),
                views.size(), unseen.size());
  if (unseen.empty()) return 0;
  std::vector<Eigen::Vector3d> anchors;
  for (const ScanWaypoint& w : path->waypoints) anchors.push_back(w.position);
  // Unseen samples sorted along the wall, so a candidate tests only those within its sideways reach.
  std::sort(unseen.begin(), unseen.end(),
            [&u](const Eigen::Vector3d& a, const Eigen::Vector3d& b) { return u.dot(a) < u.dot(b); });
  std::vector<double> along;
  for (const Eigen::Vector3d& s : unseen) along.push_back(u.dot(s));
  double max_turn = 0.0;
  for (double a : o.yaw_offsets_deg) max_turn = std::max(max_turn, std::abs(a) * M_PI / 180);
  // A level view reaches tx·depth sideways; a turned one as far as its longest ray within the depth limit.
  const double lateral = max_turn > 0 ? max_depth * std::sqrt(1 + tx * tx) : tx * max_depth;
  // Per unseen sample, how far it is unoccluded along each direction out of the face, on a grid of
  // `direction_bin` in azimuth (about the normal) and elevation (within the vertical field of view):
  // candidates look their ray up instead of marching it.
  const double bin = o.direction_bin_deg * M_PI / 180, el_max = std::atan(ty);
  const int n_az = static_cast<int>(std::ceil(M_PI / bin)), n_el = 2 * static_cast<int>(std::ceil(el_max / bin));
  const double longest = max_depth * std::sqrt(1 + tx * tx + ty * ty);
  std::vector<float> free_length(unseen.size() * n_az * n_el);
  for (std::size_t i = 0; i < unseen.size(); ++i) {
    const Eigen::Vector3d a = slab.Local(unseen[i]);
    for (int ja = 0; ja < n_az; ++ja)
      for (int je = 0; je < n_el; ++je) {
        const double az = -0.5 * M_PI + (ja + 0.5) * bin, el = (je + 0.5 - 0.5 * n_el) * bin;
        const Eigen::Vector3d dir(std::sin(az) * std::cos(el), std::cos(az) * std::cos(el), std::sin(el));
        const double length = std::min(longest, max_depth / std::max(dir.y(), 1e-3));
        free_length[(i * n_az + ja) * n_el + je] = static_cast<float>(length * slab.FreeLength(a, length * dir, skip));
      }
  }
  // A new view sees unseen sample i: inside the margin of the field of view, within max_depth, and the
  // sample unoccluded towards the camera for the distance between them.
  auto sees_unseen = [&](const View& view, int i) {
    const Eigen::Vector3d v = unseen[i] - view.centre;
    const double cy = std::cos(view.yaw), sy = std::sin(view.yaw);
    const double depth = cy * v.x() + sy * v.y(), side = -sy * v.x() + cy * v.y();
    if (depth < 0.05 || depth > max_depth || std::abs(side) > tx * depth || std::abs(v.z()) > ty * depth) return false;
    const double lu = -u.dot(v), lw = -n.dot(v), horizontal = std::hypot(lu, lw);
    if (lw <= 0) return false;
    const int ja = static_cast<int>((std::atan2(lu, lw) + 0.5 * M_PI) / bin);
    const int je = static_cast<int>(std::atan2(-v.z(), horizontal) / bin + 0.5 * n_el);
    if (ja < 0 || ja >= n_az || je < 0 || je >= n_el) return false;
    return free_length[(static_cast<std::size_t>(i) * n_az + ja) * n_el + je] >= v.norm();
  };
  std::vector<View> candidates;
  std::vector<std::vector<int>> covers;
  for (double b = along.front() - lateral; b <= along.back() + lateral + 1e-9; b += o.step) {
    const int first = static_cast<int>(std::lower_bound(along.begin(), along.end(), b - lateral) - along.begin());
    const int last = static_cast<int>(std::upper_bound(along.begin(), along.end(), b + lateral) - along.begin());
    if (first == last) continue;
    for (double a = o.min_depth * d; a <= max_depth + 1e-9; a += o.step)
      for (double z = h_min; z <= h_max + 1e-9; z += o.step) {
        const Eigen::Vector3d c = (front + a) * n + b * u + z * Eigen::Vector3d::UnitZ();
        if (!Roomy(map, c)) continue;
        bool linked = false, tested = false;
        for (double offset : o.yaw_offsets_deg) {
          const View view{c, facing + offset * M_PI / 180};
          std::vector<int> seen;
          for (int i = first; i < last; ++i)
            if (sees_unseen(view, i)) seen.push_back(i);
          if (static_cast<int>(seen.size()) < o.min_gain) continue;
          if (!tested) linked = LinkedToPath(map, c, anchors), tested = true;
          if (!linked) break;
          candidates.push_back(view);
          covers.push_back(std::move(seen));
        }
      }
  }
  spdlog::debug("hidden views: wall {}: {} candidates", wall.id, candidates.size());
  // Lazy greedy set cover: gains only shrink, so a candidate whose fresh gain still equals its entry in
  // the heap is the best. Ties go to the candidate nearest the nominal distance D, then to the least turned.
  std::vector<char> covered(unseen.size(), 0);
  using Entry = std::tuple<int, double, int>;  // gain, −tie cost, candidate
  std::priority_queue<Entry> heap;
  for (int k = 0; k < static_cast<int>(candidates.size()); ++k)
    heap.emplace(static_cast<int>(covers[k].size()),
                 -(std::abs(n.dot(candidates[k].centre) - front - d) +
                   0.1 * std::abs(std::remainder(candidates[k].yaw - facing, 2 * M_PI))),
                 k);
  int added = 0, n_recovered = 0;
  while (added < o.max_views && !heap.empty()) {
    const auto [gain, tie, best] = heap.top();
    heap.pop();
    int fresh = 0;
    for (int i : covers[best]) fresh += !covered[i];
    if (fresh < o.min_gain) continue;
    if (fresh < gain) {
      heap.emplace(fresh, tie, best);
      continue;
    }
    for (int i : covers[best]) covered[i] = 1;
    n_recovered += fresh;
    // Cheapest insertion: before the first waypoint, between two, or after the last.
    std::vector<ScanWaypoint>& w = path->waypoints;
    const Eigen::Vector3d& c = candidates[best].centre;
    std::size_t at = 0;
    double cost = (c - w.front().position).norm();
    for (std::size_t i = 0; i + 1 < w.size(); ++i) {
      const double extra = (c - w[i].position).norm() + (w[i + 1].position - c).norm() -
                           (w[i + 1].position - w[i].position).norm();
      if (extra < cost) cost = extra, at = i + 1;
    }
    if ((c - w.back().position).norm() < cost) at = w.size();
    w.insert(w.begin() + static_cast<std::ptrdiff_t>(at),
             ScanWaypoint{c, std::remainder(candidates[best].yaw, 2 * M_PI)});
    ++added;
  }
  if (recovered) *recovered = n_recovered;
  return added;
}

}  // namespace mavis
