#include "flight/planning/trajectory_optimizer.h"

#include <algorithm>
#include <ctime>
#include <cmath>
#include <limits>

#include "core/error.h"

namespace mavis {
namespace {

// Thread CPU time: what one core spends, unaffected by other processes on a shared machine.
using CpuTime = double;
CpuTime Now() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}
double MillisecondsSince(CpuTime t0) { return Now() - t0; }

// Arc length reached at time t by a trapezoidal profile over `length`, starting at v0 and
// ending at rest; `duration` receives the total time.
struct Trapezoid {
  double v0, v, a, length, t1, t2, t3, s1, s2;
  Trapezoid(double length_, double v0_, double vmax, double amax) : v0(std::min(v0_, vmax)), v(vmax), a(amax), length(length_) {
    // Peak speed limited by the distance available for speeding up and slowing down.
    const double v_peak = std::sqrt(std::max(0.0, (2 * a * length + v0 * v0) / 2));
    v = std::max(std::min(v, v_peak), 1e-3);
    if (v0 > v) v0 = v;
    t1 = (v - v0) / a;
    s1 = (v0 + v) / 2 * t1;
    const double s_dec = v * v / (2 * a);
    s2 = std::max(s1, length - s_dec);
    t2 = t1 + (s2 - s1) / v;
    t3 = t2 + v / a;
  }
  double At(double t) const {
    if (t <= t1) return v0 * t + 0.5 * a * t * t;
    if (t <= t2) return s1 + v * (t - t1);
    const double tau = std::min(t, t3) - t2;
    return std::min(length, s2 + v * tau - 0.5 * a * tau * tau);
  }
};

}  // namespace

void TrajectoryOptions::Check() const {
  MAVIS_CHECK_INPUT(max_velocity > 0 && max_acceleration > 0 && max_jerk > 0,
                    "trajectory: max_velocity, max_acceleration and max_jerk must be positive ({}, {}, {})",
                    max_velocity, max_acceleration, max_jerk);
  MAVIS_CHECK_INPUT(control_spacing > 0, "trajectory: control_spacing must be positive, got {}", control_spacing);
  MAVIS_CHECK_INPUT(lambda_collision >= 0 && lambda_smooth >= 0 && lambda_feasibility >= 0,
                    "trajectory: the weights lambda_* must be >= 0");
  MAVIS_CHECK_INPUT(safe_distance >= 0, "trajectory: safe_distance must be >= 0, got {}", safe_distance);
  MAVIS_CHECK_INPUT(max_rebounds >= 1, "trajectory: max_rebounds must be >= 1, got {}", max_rebounds);
  MAVIS_CHECK_INPUT(feasibility_tolerance >= 1, "trajectory: feasibility_tolerance must be >= 1, got {}",
                    feasibility_tolerance);
  lbfgs.Check();
  astar.Check();
}

TrajectoryOptimizer::TrajectoryOptimizer(TrajectoryOptions options)
    : options_(options),
      astar_(options.astar),
      fine_astar_([&] {
        AStarOptions fine = options.astar;
        fine.coarsening = 1;
        return fine;
      }()),
      global_astar_([&] {
        AStarOptions global = options.astar;
        global.search_margin = std::max(global.search_margin, 6.0);
        global.coarsening = 1;
        // A route that needs more leaves the box or fills a large pocket: the map-wide search on
        // a coarser lattice is cheaper than the rest of this one.
        global.max_expansions = std::min(global.max_expansions, 250000);
        return global;
      }()),
      map_astar_([&] {
        AStarOptions wide = options.astar;
        // Bounds the cost of a goal with no route at all (a pocket sealed by inflation): the routes
        // of the generated presets need under 100 000.
        wide.max_expansions = std::min(wide.max_expansions, 500000);
        return wide;
      }()) {
  options_.Check();
}

AStarResult TrajectoryOptimizer::GlobalRoute(const VoxelMap& map, const Eigen::Vector3d& start,
                                             const Eigen::Vector3d& goal) {
  AStarResult local = global_astar_.Search(map, start, goal);
  const Eigen::AlignedBox3d extent = map.Extent();
  if (local.found || extent.isEmpty() || map.Blocked(goal)) return local;
  // The route may leave the box (a door beyond it, a room entered from the far side): search the
  // whole map, coarsening the lattice until the box fits the cell cap, and at least twice when the
  // local search ran out of expansions.
  Eigen::AlignedBox3d box = extent;
  box.extend(start);
  box.extend(goal);
  const Eigen::Vector3d voxels = box.sizes() / map.resolution() + Eigen::Vector3d::Ones();
  int k = local.expansions >= global_astar_.options().max_expansions ? 2 : 1;
  while (k < 8 && voxels.prod() / (k * k * k) > static_cast<double>(map_astar_.options().max_cells)) ++k;
  AStarResult wide = map_astar_.Search(map, start, goal, box, k);
  wide.expansions += local.expansions;
  return wide;
}

bool TrajectoryOptimizer::PlanToGoal(const VoxelMap& map, const TrajectoryStart& start, const Eigen::Vector3d& goal,
                                     UniformBspline* trajectory, TrajectoryStats* stats) {
  std::vector<Eigen::Vector3d> waypoints{goal}, route;
  double global_ms = 0.0;
  int global_expansions = 0;
  if (map.SegmentBlocked(start.position, goal)) {
    const auto t0 = Now();
    const AStarResult found = GlobalRoute(map, start.position, goal);
    global_expansions = found.expansions;
    if (found.found) {
      route = found.path;
      waypoints = ShortcutPath(map, route);
      waypoints.erase(waypoints.begin());
    }
    global_ms = MillisecondsSince(t0);
    if (!found.found) {
      *stats = TrajectoryStats{};
      stats->t_astar_ms = global_ms;
      stats->astar_expansions = global_expansions;
      return false;
    }
  }
  bool ok = Plan(map, start, waypoints, trajectory, stats);
  if (!ok && route.empty()) {
    const auto t0 = Now();
    const AStarResult found = GlobalRoute(map, start.position, goal);
    if (found.found) route = found.path;
    global_ms += MillisecondsSince(t0);
    global_expansions += found.expansions;
  }
  // Corners of the shortcut path cut too close: follow the full voxel path instead, then the
  // same with control points twice as dense (the curve hugs its control polygon closer).
  for (const double spacing : {options_.control_spacing, 0.5 * options_.control_spacing}) {
    if (ok || route.empty()) break;
    const double spent_ms = stats->t_generate_ms + stats->t_optimize_ms + stats->t_astar_ms;
    ok = PlanWithSpacing(map, start, std::vector<Eigen::Vector3d>(route.begin() + 1, route.end()), spacing, trajectory,
                         stats);
    stats->t_optimize_ms += spent_ms;
  }
  stats->t_astar_ms += global_ms;
  stats->astar_expansions += global_expansions;
  return ok;
}

UniformBspline TrajectoryOptimizer::InitialTrajectory(const TrajectoryStart& start,
                                                      const std::vector<Eigen::Vector3d>& waypoints,
                                                      double control_spacing) const {
  MAVIS_CHECK_INPUT(!waypoints.empty(), "trajectory: no goal given");
  std::vector<Eigen::Vector3d> poly{start.position};
  for (const auto& w : waypoints)
    if ((w - poly.back()).norm() > 1e-9) poly.push_back(w);
  std::vector<double> cumulative{0.0};
  for (std::size_t i = 1; i < poly.size(); ++i) cumulative.push_back(cumulative.back() + (poly[i] - poly[i - 1]).norm());
  const double length = cumulative.back();
  const double dt = (control_spacing > 0 ? control_spacing : options_.control_spacing) / options_.max_velocity;
  const Trapezoid profile(length, start.velocity.norm(), options_.max_velocity, 0.7 * options_.max_acceleration);
  const int k_total = std::max(4, static_cast<int>(std::ceil(profile.t3 / dt)));
  const double time_scale = profile.t3 / (k_total * dt);  // stretch so the profile ends on a knot
  auto at_length = [&](double s) {
    const std::size_t i = std::min<std::size_t>(
        poly.size() - 2, std::upper_bound(cumulative.begin(), cumulative.end(), s) - cumulative.begin() - 1);
    if (poly.size() == 1) return poly[0];
    const double seg = cumulative[i + 1] - cumulative[i];
    return Eigen::Vector3d(poly[i] + (poly[i + 1] - poly[i]) * (seg > 0 ? (s - cumulative[i]) / seg : 0.0));
  };
  std::vector<Eigen::Vector3d> q(k_total + 3);
  BoundaryControlPoints(start.position, start.velocity, start.acceleration, dt, q.data());
  for (int k = 2; k <= k_total - 2; ++k) q[k + 1] = at_length(profile.At(k * dt * time_scale));
  for (int i = k_total; i <= k_total + 2; ++i) q[i] = poly.back();
  return UniformBspline(std::move(q), dt);
}

bool TrajectoryOptimizer::InCollision(const VoxelMap& map, const UniformBspline& trajectory) {
  const auto& q = trajectory.control_points();
  const double half = 0.5 * map.resolution();
  for (std::size_t k = 0; k + 3 < q.size(); ++k) {
    double span = 0;
    for (int i = 0; i < 3; ++i) span = std::max(span, (q[k + i + 1] - q[k + i]).norm());
    const int samples = std::max(2, static_cast<int>(std::ceil(span / half)));
    for (int s = 0; s <= samples; ++s)
      if (map.Blocked(trajectory.Position((k + static_cast<double>(s) / samples) * trajectory.dt()))) return true;
  }
  return false;
}

bool TrajectoryOptimizer::AddAnchors(const VoxelMap& map, const std::vector<Eigen::Vector3d>& q, double dt,
                                     std::vector<AnchorPair>* pairs, TrajectoryStats* stats, bool* any) {
  const int n = static_cast<int>(q.size());
  const int first = 3, last = n - 4;  // free control points
  *any = false;
  if (last < first) return true;
  std::vector<char> hit_flag(n, 0);
  std::vector<Eigen::Vector3d> hit(n);
  const UniformBspline curve(q, dt);
  const double half = 0.5 * map.resolution();
  for (int i = first; i <= last; ++i)
    if (map.Blocked(q[i])) { hit_flag[i] = 1; hit[i] = q[i]; }
  for (int k = 0; k + 3 < n; ++k) {
    double span = 0;
    for (int i = 0; i < 3; ++i) span = std::max(span, (q[k + i + 1] - q[k + i]).norm());
    const int samples = std::max(2, static_cast<int>(std::ceil(span / half)));
    for (int s = 0; s <= samples; ++s) {
      const double u = static_cast<double>(s) / samples;
      const Eigen::Vector3d p = curve.Position((k + u) * dt);
      if (!map.Blocked(p)) continue;
      const int i = std::clamp(u < 0.5 ? k + 1 : k + 2, first, last);
      if (!hit_flag[i]) { hit_flag[i] = 1; hit[i] = p; }
    }
  }
  for (int a = first; a <= last; ++a) {
    if (!hit_flag[a]) continue;
    int b = a;
    while (b + 1 <= last && hit_flag[b + 1]) ++b;
    *any = true;
    int ia = a - 1, ib = b + 1;
    while (ia > 0 && map.Blocked(q[ia])) --ia;
    while (ib < n - 1 && map.Blocked(q[ib])) ++ib;
    const auto t0 = Now();
    AStarResult guide = astar_.Search(map, q[ia], q[ib]);
    stats->astar_expansions += guide.expansions;
    if (!guide.found && astar_.options().coarsening > 1) {  // a gap narrower than the coarse cells
      guide = fine_astar_.Search(map, q[ia], q[ib]);
      stats->astar_expansions += guide.expansions;
    }
    stats->t_astar_ms += MillisecondsSince(t0);
    if (!guide.found) return false;
    const auto& path = guide.path;
    for (int i = a; i <= b; ++i) {
      Eigen::Vector3d tangent = q[i + 1] - q[i - 1];
      if (tangent.norm() < 1e-9) tangent = q[ib] - q[ia];
      tangent.normalize();
      // Guide point: where the plane through Q_i normal to the tangent cuts the guide path.
      Eigen::Vector3d g = path.front();
      double best = std::numeric_limits<double>::infinity();
      for (std::size_t k = 0; k + 1 < path.size(); ++k) {
        const double s0 = (path[k] - q[i]).dot(tangent), s1 = (path[k + 1] - q[i]).dot(tangent);
        if ((s0 <= 0 && s1 >= 0) || (s0 >= 0 && s1 <= 0)) {
          const double w = std::abs(s1 - s0) > 1e-12 ? s0 / (s0 - s1) : 0.0;
          const Eigen::Vector3d c = path[k] + w * (path[k + 1] - path[k]);
          if ((c - q[i]).norm() < best) { best = (c - q[i]).norm(); g = c; }
        }
      }
      if (!std::isfinite(best))
        for (const auto& p : path)
          if ((p - q[i]).norm() < best) { best = (p - q[i]).norm(); g = p; }
      Eigen::Vector3d v = g - hit[i];
      const double dist = v.norm();
      if (dist < 1e-6) continue;
      v /= dist;
      // Anchor: the last free point before the obstacle, marching from the guide to the hit.
      const int steps = std::max(2, static_cast<int>(std::ceil(dist / (0.5 * half))));
      Eigen::Vector3d anchor = g;
      bool found = false;
      for (int s = 1; s <= steps; ++s) {
        const Eigen::Vector3d p = g - v * (dist * s / steps);
        if (map.Blocked(p)) { found = true; break; }
        anchor = p;
      }
      if (!found) continue;
      bool duplicate = false;
      for (const AnchorPair& pair : *pairs)
        if (pair.index == i && pair.v.dot(v) > 0.95 && (pair.p - anchor).norm() < map.resolution()) duplicate = true;
      if (!duplicate) pairs->push_back({i, anchor, v});
    }
    a = b;
  }
  return true;
}

void TrajectoryOptimizer::Optimize(std::vector<Eigen::Vector3d>* q_ptr, double dt, const std::vector<AnchorPair>& pairs,
                                   double lambda_c, TrajectoryStats* stats) {
  std::vector<Eigen::Vector3d>& q = *q_ptr;
  const int n = static_cast<int>(q.size());
  const int first = 3, free_count = n - 6;
  if (free_count <= 0) return;
  std::vector<Eigen::Vector3d> work = q, grad(n), g_s(n), g_d(n), g_c(n);
  const Eigen::Vector3d limits(options_.max_velocity, options_.max_acceleration, options_.max_jerk);
  auto cost = [&](const Eigen::VectorXd& x, Eigen::VectorXd* gx) {
    for (int i = 0; i < free_count; ++i) work[first + i] = x.segment<3>(3 * i);
    std::fill(g_s.begin(), g_s.end(), Eigen::Vector3d::Zero());
    std::fill(g_d.begin(), g_d.end(), Eigen::Vector3d::Zero());
    std::fill(g_c.begin(), g_c.end(), Eigen::Vector3d::Zero());
    const double js = SmoothnessCost(work, &g_s);
    const double jd = FeasibilityCost(work, dt, limits, options_.feasibility_weights, &g_d);
    const double jc = CollisionCost(work, pairs, options_.safe_distance, &g_c);
    for (int i = 0; i < free_count; ++i)
      gx->segment<3>(3 * i) = options_.lambda_smooth * g_s[first + i] + options_.lambda_feasibility * g_d[first + i] +
                              lambda_c * g_c[first + i];
    return options_.lambda_smooth * js + options_.lambda_feasibility * jd + lambda_c * jc;
  };
  Eigen::VectorXd x(3 * free_count);
  for (int i = 0; i < free_count; ++i) x.segment<3>(3 * i) = q[first + i];
  const LbfgsSummary summary = MinimizeLbfgs(cost, &x, options_.lbfgs);
  stats->iterations += summary.iterations;
  for (int i = 0; i < free_count; ++i) q[first + i] = x.segment<3>(3 * i);
}

bool TrajectoryOptimizer::Plan(const VoxelMap& map, const TrajectoryStart& start,
                               const std::vector<Eigen::Vector3d>& waypoints, UniformBspline* trajectory,
                               TrajectoryStats* stats) {
  return PlanWithSpacing(map, start, waypoints, options_.control_spacing, trajectory, stats);
}

bool TrajectoryOptimizer::PlanWithSpacing(const VoxelMap& map, const TrajectoryStart& start,
                                          const std::vector<Eigen::Vector3d>& waypoints, double control_spacing,
                                          UniformBspline* trajectory, TrajectoryStats* stats) {
  *stats = TrajectoryStats{};
  const auto t_begin = Now();
  UniformBspline initial = InitialTrajectory(start, waypoints, control_spacing);
  stats->t_generate_ms = MillisecondsSince(t_begin);
  const auto t_opt = Now();
  std::vector<Eigen::Vector3d> q = initial.control_points();
  double dt = initial.dt();
  std::vector<AnchorPair> pairs;
  double lambda_c = options_.lambda_collision;
  bool ok = true;
  for (int rebound = 0; rebound <= options_.max_rebounds; ++rebound) {
    bool any = false;
    const std::size_t before = pairs.size();
    if (!AddAnchors(map, q, dt, &pairs, stats, &any)) {
      ok = false;
      break;
    }
    if (!any && rebound > 0) break;
    if (any && rebound > 0) lambda_c *= pairs.size() == before ? 4 : 2;  // still colliding: push harder
    stats->rebounds = rebound;
    Optimize(&q, dt, pairs, lambda_c, stats);
  }
  // Time re-allocation: stretch Δt until velocity, acceleration and jerk are within limits.
  for (int k = 0; k < 4 && ok; ++k) {
    const Eigen::Vector3d m = UniformBspline(q, dt).MaxDerivatives();
    const double ratio = std::max({m[0] / options_.max_velocity, std::sqrt(m[1] / options_.max_acceleration),
                                   std::cbrt(m[2] / options_.max_jerk)});
    if (ratio <= options_.feasibility_tolerance) break;
    dt *= ratio;
    BoundaryControlPoints(start.position, start.velocity, start.acceleration, dt, q.data());
    ++stats->reallocations;
  }
  *trajectory = UniformBspline(q, dt);
  stats->success = ok && !InCollision(map, *trajectory);
  stats->t_optimize_ms = MillisecondsSince(t_opt) - stats->t_astar_ms;
  stats->control_points = static_cast<int>(q.size());
  stats->length = trajectory->Length();
  stats->duration = trajectory->Duration();
  stats->max_derivatives = trajectory->MaxDerivatives();
  return stats->success;
}

}  // namespace mavis
