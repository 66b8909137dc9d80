// The paper's planning table, random start/goal pairs in a cluttered hall and a narrow
// tunnel, and tracking error at three speeds; writes benchmarks/results/planning.json.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "benchmarks/machine.h"
#include "capture/raycaster.h"
#include "core/fs.h"
#include "datasets/mesh_sampling.h"
#include "datasets/site_generator.h"
#include "flight/control/flight_sim.h"
#include "flight/planning/trajectory_optimizer.h"

#ifdef MAVIS_HAVE_OMPL
#include <ompl/base/objectives/PathLengthOptimizationObjective.h>
#include <ompl/base/spaces/RealVectorStateSpace.h>
#include <ompl/geometric/PathGeometric.h>
#include <ompl/geometric/SimpleSetup.h>
#include <ompl/geometric/planners/rrt/RRTstar.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>
#endif

namespace mavis {
namespace {

using Clock = std::chrono::steady_clock;

struct Box {
  Eigen::Vector3d lo, hi;
  double Distance(const Eigen::Vector3d& p) const {
    const Eigen::Vector3d d = (lo - p).cwiseMax(p - hi).cwiseMax(0.0);
    return d.norm();
  }
};

// A synthetic map: the true geometry (boxes) and the world model built from surface samples.
struct TestMap {
  std::string name;
  std::vector<Box> boxes;
  Eigen::AlignedBox3d bounds;
  double inflation = 0.3;
  VoxelMap world{0.1};
  // Generated sites: the mesh ray cast for the true clearance (98 directions, so a contact is a
  // clearance under `contact`, the distance a 5 ms sample can skip at 2 m/s) and face normals
  // to tell points inside closed solids.
  std::shared_ptr<const SiteRaycaster> raycaster;
  std::vector<Eigen::Vector3f> face_normals;
  double contact = 0.0;
  bool Inside(const Eigen::Vector3d& p) const {
    for (float dz : {1.0f, -1.0f}) {
      const Eigen::Vector3f o = p.cast<float>(), d(0, 0, dz);
      float t;
      std::uint32_t f;
      raycaster->Intersect(1, &o, &d, 0.0f, 1e4f, &t, &f);
      if (f != kNoHit && face_normals[f].dot(d) > 0) return true;  // the back of a face: inside
    }
    return false;
  }
  double Clearance(const Eigen::Vector3d& p) const {
    if (raycaster) return Inside(p) ? -1.0 : raycaster->Clearance(p, 5.0);
    double d = std::numeric_limits<double>::infinity();
    for (const Box& b : boxes) d = std::min(d, b.Distance(p));
    return d;
  }
  void Build() {
    std::vector<Eigen::Vector3d> points;
    const double step = 0.05;
    for (const Box& b : boxes) {
      const Eigen::Vector3d size = b.hi - b.lo;
      const Eigen::Vector3i n = (size / step).array().ceil().cast<int>().max(1);
      for (int i = 0; i <= n.x(); ++i)
        for (int j = 0; j <= n.y(); ++j)
          for (int k = 0; k <= n.z(); ++k) {
            if (i != 0 && i != n.x() && j != 0 && j != n.y() && k != 0 && k != n.z()) continue;  // surface only
            points.push_back(b.lo + Eigen::Vector3d(size.x() * i / n.x(), size.y() * j / n.y(), size.z() * k / n.z()));
          }
    }
    world = BuildWorldModel(points, 0.1, inflation);
  }
};

TestMap PaperCase(const std::string& name, double obstacle_width, double inflation) {
  TestMap m;
  m.name = name;
  m.inflation = inflation;
  m.bounds = Eigen::AlignedBox3d(Eigen::Vector3d(-2, -6, 0), Eigen::Vector3d(8, 6, 4));
  if (obstacle_width > 0)
    m.boxes.push_back({Eigen::Vector3d(3 - 0.2, -obstacle_width / 2, 0), Eigen::Vector3d(3 + 0.2, obstacle_width / 2, 4)});
  m.Build();
  return m;
}

// 30 x 20 x 5 m hall: floor, roof, outer walls, 40 pillars and crates.
TestMap ClutteredHall() {
  TestMap m;
  m.name = "cluttered";
  m.bounds = Eigen::AlignedBox3d(Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(30, 20, 5));
  m.boxes = {{{-0.2, -0.2, -0.2}, {30.2, 20.2, 0}}, {{-0.2, -0.2, 5}, {30.2, 20.2, 5.2}},
             {{-0.2, -0.2, 0}, {0, 20.2, 5}},        {{30, -0.2, 0}, {30.2, 20.2, 5}},
             {{0, -0.2, 0}, {30, 0, 5}},             {{0, 20, 0}, {30, 20.2, 5}}};
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> ux(2, 28), uy(2, 18), us(0.4, 1.2), uh(0.8, 2.5);
  for (int i = 0; i < 40; ++i) {
    const Eigen::Vector3d c(ux(rng), uy(rng), 0);
    const double sx = us(rng), sy = us(rng), h = i % 3 == 0 ? uh(rng) : 5.0;
    m.boxes.push_back({c - Eigen::Vector3d(sx / 2, sy / 2, 0), c + Eigen::Vector3d(sx / 2, sy / 2, h)});
  }
  m.Build();
  return m;
}

// 40 m tunnel, 3 m wide and 3 m tall, with a baffle every 5 m whose doorway is 0.9 m wide:
// 0.3 m of free space after 0.3 m inflation on both sides (the paper's narrow corridor).
TestMap NarrowTunnel() {
  TestMap m;
  m.name = "tunnel";
  m.bounds = Eigen::AlignedBox3d(Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(40, 3, 3));
  m.boxes = {{{-0.2, -0.2, -0.2}, {40.2, 3.2, 0}}, {{-0.2, -0.2, 3}, {40.2, 3.2, 3.2}}, {{-0.2, -0.2, 0}, {40.2, 0, 3}},
             {{-0.2, 3, 0}, {40.2, 3.2, 3}},        {{-0.2, 0, 0}, {0, 3, 3}},           {{40, 0, 0}, {40.2, 3, 3}}};
  const double door = 0.9;
  for (int k = 1; k < 8; ++k) {
    const double x = 5.0 * k, y0 = k % 2 ? 0.4 : 3.0 - 0.4 - door;  // doorway near alternating sides
    m.boxes.push_back({{x - 0.1, 0, 0}, {x + 0.1, y0, 3}});
    m.boxes.push_back({{x - 0.1, y0 + door, 0}, {x + 0.1, 3, 3}});
    m.boxes.push_back({{x - 0.1, y0, 2.2}, {x + 0.1, y0 + door, 3}});
  }
  m.Build();
  return m;
}

// A generated site (`mavis site generate --preset NAME`): world model from mesh samples
// (400 /m², inflation 0.3 m), the true geometry is the mesh.
TestMap SiteMap(const std::string& preset) {
  SiteOptions site_options;
  site_options.preset = preset;
  site_options.texture_size = 64;
  const Site site = GenerateSite(site_options);
  TestMap m;
  m.name = preset + " preset";
  m.bounds = Eigen::AlignedBox3d(site.bounds_min, site.bounds_max);
  MeshSamplingOptions sampling;
  sampling.density = 400.0;
  const LabelledCloud cloud = SampleSite(site, sampling);
  std::vector<Eigen::Vector3d> points;
  points.reserve(cloud.size());
  for (const auto& p : cloud.points) points.push_back(p.cast<double>());
  m.world = BuildWorldModel(points, 0.1, m.inflation);
  m.raycaster = std::make_shared<SiteRaycaster>(site.mesh);
  for (const Eigen::Vector3i& f : site.mesh.faces)
    m.face_normals.push_back(
        (site.mesh.vertices[f[1]] - site.mesh.vertices[f[0]]).cross(site.mesh.vertices[f[2]] - site.mesh.vertices[f[0]]).normalized());
  m.contact = 0.02;
  return m;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

// Samples the trajectory every 5 ms: true clearance and speed/acceleration peaks.
struct TrajectoryCheck {
  double min_clearance = std::numeric_limits<double>::infinity();
  double max_speed = 0, max_acceleration = 0;
};
TrajectoryCheck Check(const TestMap& map, const UniformBspline& traj) {
  TrajectoryCheck c;
  for (double t = 0; t <= traj.Duration(); t += 0.005) {
    Eigen::Vector3d p, v, a;
    traj.Evaluate(t, &p, &v, &a);
    c.min_clearance = std::min(c.min_clearance, map.Clearance(p));
    c.max_speed = std::max(c.max_speed, v.norm());
    c.max_acceleration = std::max(c.max_acceleration, a.norm());
  }
  return c;
}

#ifdef MAVIS_HAVE_OMPL
namespace ob = ompl::base;
namespace og = ompl::geometric;
struct RrtResult {
  bool solved = false;
  double first_ms = 0, first_length = 0, budget_length = 0;
};
RrtResult RunRrtStar(const TestMap& map, const Eigen::Vector3d& s, const Eigen::Vector3d& g, double budget_s) {
  RrtResult out;
  for (int pass = 0; pass < 2; ++pass) {
    auto space = std::make_shared<ob::RealVectorStateSpace>(3);
    ob::RealVectorBounds bounds(3);
    for (int a = 0; a < 3; ++a) bounds.setLow(a, map.bounds.min()[a]), bounds.setHigh(a, map.bounds.max()[a]);
    space->setBounds(bounds);
    og::SimpleSetup setup(space);
    setup.setStateValidityChecker([&](const ob::State* st) {
      const auto* v = st->as<ob::RealVectorStateSpace::StateType>();
      return !map.world.Blocked(Eigen::Vector3d(v->values[0], v->values[1], v->values[2]));
    });
    setup.getSpaceInformation()->setStateValidityCheckingResolution(0.05 / space->getMaximumExtent());
    ob::ScopedState<> start(space), goal(space);
    for (int a = 0; a < 3; ++a) start[a] = s[a], goal[a] = g[a];
    setup.setStartAndGoalStates(start, goal);
    auto planner = std::make_shared<og::RRTstar>(setup.getSpaceInformation());
    setup.setPlanner(planner);
    auto objective = std::make_shared<ob::PathLengthOptimizationObjective>(setup.getSpaceInformation());
    // First pass stops at the first solution; the second keeps improving for the budget.
    objective->setCostThreshold(ob::Cost(pass == 0 ? std::numeric_limits<double>::infinity() : 0.0));
    setup.setOptimizationObjective(objective);
    const auto t0 = Clock::now();
    const ob::PlannerStatus status = setup.solve(pass == 0 ? 1.0 : budget_s);
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    if (status != ob::PlannerStatus::EXACT_SOLUTION) return out;
    const double length = setup.getSolutionPath().length();
    if (pass == 0) out.first_ms = ms, out.first_length = length;
    else out.budget_length = length;
  }
  out.solved = true;
  return out;
}
#endif

nlohmann::json PaperTable(int repeats) {
  nlohmann::json rows = nlohmann::json::array();
  struct Case { std::string name; double distance, width, inflation; };
  const std::vector<Case> cases = {{"no obstacle", 2, 0, 0.3}, {"no obstacle", 4, 0, 0.3}, {"no obstacle", 6, 0, 0.3},
                                   {"small obstacle", 6, 0.4, 0.3}, {"large obstacle", 6, 2.4, 0.6}};
  for (const Case& c : cases) {
    const TestMap map = PaperCase(c.name, c.width, c.inflation);
    TrajectoryOptions options;
    TrajectoryOptimizer planner(options);
    TrajectoryStart start;
    start.position = Eigen::Vector3d(0, 0.05, 1.5);
    const Eigen::Vector3d goal(c.distance, 0.05, 1.5);
    std::vector<double> tg, topt, tastar, total;
    int solved = 0;
    UniformBspline traj;
    TrajectoryStats stats;
    for (int r = 0; r < repeats; ++r) {
      const bool ok = planner.Plan(map.world, start, {goal}, &traj, &stats);
      solved += ok;
      tg.push_back(stats.t_generate_ms);
      topt.push_back(stats.t_optimize_ms);
      tastar.push_back(stats.t_astar_ms);
      total.push_back(stats.t_generate_ms + stats.t_optimize_ms + stats.t_astar_ms);
    }
    const TrajectoryCheck check = Check(map, traj);
    nlohmann::json row = {{"case", c.name},
                          {"D", c.distance},
                          {"obstacle_width", c.width},
                          {"inflation", c.inflation},
                          {"T_G_ms", Median(tg)},
                          {"T_opt_ms", Median(topt)},
                          {"T_Astar_ms", Median(tastar)},
                          {"total_ms_median", Median(total)},
                          {"total_ms_max", *std::max_element(total.begin(), total.end())},
                          {"L_final", stats.length},
                          {"solved", solved},
                          {"runs", repeats},
                          {"rebounds", stats.rebounds},
                          {"min_true_clearance", check.min_clearance},
                          {"max_speed", check.max_speed},
                          {"max_acceleration", check.max_acceleration}};
#ifdef MAVIS_HAVE_OMPL
    ompl::msg::setLogLevel(ompl::msg::LOG_NONE);
    ompl::RNG::setSeed(42);
    std::vector<double> first_ms, first_len, budget_len;
    int rrt_solved = 0;
    for (int r = 0; r < 10; ++r) {
      const RrtResult rrt = RunRrtStar(map, start.position, goal, 0.05);
      if (!rrt.solved) continue;
      ++rrt_solved;
      first_ms.push_back(rrt.first_ms);
      first_len.push_back(rrt.first_length);
      budget_len.push_back(rrt.budget_length);
    }
    row["rrtstar"] = {{"solved", rrt_solved}, {"runs", 10}, {"first_solution_ms", Median(first_ms)},
                      {"first_length", Median(first_len)}, {"length_after_50ms", Median(budget_len)}};
#endif
    std::printf("%-15s D %.0f  T_G %.3f  T_opt %.3f  T_A* %.3f  total %.3f ms  L %.3f  solved %d/%d\n", c.name.c_str(),
                c.distance, Median(tg), Median(topt), Median(tastar), Median(total), stats.length, solved, repeats);
    rows.push_back(row);
  }
  return rows;
}

nlohmann::json RandomPairs(const TestMap& map, int pairs, unsigned seed) {
  TrajectoryOptions options;
  options.safe_distance = 0.1;  // the tunnel's doorways leave 0.3 m
  TrajectoryOptimizer planner(options);
  std::mt19937 rng(seed);
  const Eigen::Vector3d lo = map.bounds.min() + Eigen::Vector3d(0.5, 0.5, 0.8);
  const Eigen::Vector3d hi = map.bounds.max() - Eigen::Vector3d(0.5, 0.5, 0.8);
  auto sample = [&]() {
    for (;;) {
      Eigen::Vector3d p;
      for (int a = 0; a < 3; ++a) p[a] = std::uniform_real_distribution<double>(lo[a], hi[a])(rng);
      if (!map.world.Blocked(p) && map.Clearance(p) > map.inflation + 0.1) return p;
    }
  };
  int success = 0, collisions = 0, over_v = 0, over_a = 0, no_route = 0;
  double worst_v = 0, worst_a = 0, min_clearance = std::numeric_limits<double>::infinity();
  std::vector<double> ms, lengths;
  for (int i = 0; i < pairs; ++i) {
    TrajectoryStart start;
    start.position = sample();
    Eigen::Vector3d goal = sample();
    while ((goal - start.position).norm() < 3.0) goal = sample();
    UniformBspline traj;
    TrajectoryStats stats;
    const bool ok = planner.PlanToGoal(map.world, start, goal, &traj, &stats);
    ms.push_back(stats.t_generate_ms + stats.t_optimize_ms + stats.t_astar_ms);
    if (const char* debug = std::getenv("MAVIS_DEBUG"); debug && std::string(debug) == "2")
      std::printf("  pair %d: %.2f ms (A* %.2f ms, %d expansions, %d rebounds)\n", i, ms.back(), stats.t_astar_ms,
                  stats.astar_expansions, stats.rebounds);
    if (!ok) {
      // No control points: the global A* found no route in the inflated map (search box and
      // expansion caps included), as opposed to an optimiser that could not clear the obstacles.
      no_route += stats.control_points == 0;
      if (std::getenv("MAVIS_DEBUG"))
        std::printf("  fail %d: (%.2f %.2f %.2f) -> (%.2f %.2f %.2f) rebounds %d astar %.1f ms %d expansions cps %d len %.2f\n", i,
                    start.position.x(), start.position.y(), start.position.z(), goal.x(), goal.y(), goal.z(), stats.rebounds,
                    stats.t_astar_ms, stats.astar_expansions, stats.control_points, stats.length);
      continue;
    }
    ++success;
    lengths.push_back(stats.length);
    const TrajectoryCheck c = Check(map, traj);
    collisions += c.min_clearance <= map.contact;
    min_clearance = std::min(min_clearance, c.min_clearance);
    worst_v = std::max(worst_v, c.max_speed / options.max_velocity);
    worst_a = std::max(worst_a, c.max_acceleration / options.max_acceleration);
    over_v += c.max_speed > 1.1 * options.max_velocity;
    over_a += c.max_acceleration > 1.1 * options.max_acceleration;
  }
  std::printf("%-10s success %d/%d (no route %d)  collisions %d  min clearance %.3f m  v/vmax %.3f  a/amax %.3f  median %.2f ms\n",
              map.name.c_str(), success, pairs, no_route, collisions, min_clearance, worst_v, worst_a, Median(ms));
  return {{"map", map.name},
          {"pairs", pairs},
          {"success", success},
          {"no_route", no_route},
          {"collisions", collisions},
          {"min_true_clearance", min_clearance},
          {"inflation", map.inflation},
          {"max_velocity_ratio", worst_v},
          {"max_acceleration_ratio", worst_a},
          {"over_1.1_velocity", over_v},
          {"over_1.1_acceleration", over_a},
          {"plan_ms_median", Median(ms)},
          {"plan_ms_max", ms.empty() ? 0.0 : *std::max_element(ms.begin(), ms.end())},
          {"length_median", Median(lengths)}};
}

nlohmann::json Tracking() {
  // Path 1: rectangle 8 x 4 m; path 2: figure eight 8 x 4 m; path 3: a climbing zigzag.
  std::vector<std::vector<Eigen::Vector3d>> paths(3);
  paths[0] = {{8, 0, 1.5}, {8, 4, 1.5}, {0, 4, 1.5}, {0, 0, 1.5}, {8, 0, 1.5}, {8, 4, 1.5}, {0, 4, 1.5}, {0, 0, 1.5}};
  for (int k = 1; k <= 32; ++k) {
    const double s = 2 * M_PI * k / 32;
    paths[1].emplace_back(4 * std::sin(s), 2 * std::sin(2 * s), 1.5);
  }
  for (int k = 1; k <= 8; ++k) paths[2].emplace_back(2.0 * k, k % 2 ? 2.0 : -2.0, 1.0 + 0.2 * k);
  const Eigen::Vector3d origins[3] = {{0, 0, 1.5}, {0, 0, 1.5}, {0, 0, 1.0}};
  nlohmann::json rows = nlohmann::json::array();
  const VoxelMap empty(0.1);
  for (int p = 0; p < 3; ++p)
    for (double speed : {1.0, 1.75, 2.5}) {
      TrajectoryOptions options;
      options.max_velocity = speed;
      options.max_acceleration = 3.0;
      TrajectoryOptimizer planner(options);
      TrajectoryStart start;
      start.position = origins[p];
      UniformBspline traj;
      TrajectoryStats stats;
      planner.Plan(empty, start, paths[p], &traj, &stats);
      const ReferenceFunction ref = [&](double t) {
        ReferenceState r;
        traj.Evaluate(t, &r.position, &r.velocity, &r.acceleration);
        return r;
      };
      QuadrotorParams quad;
      quad.seed = 100 + p;
      FlightSimOptions sim;
      sim.duration = traj.Duration();
      sim.record_rate = 20.0;
      const FlightRecord record = FlyReference(ref, quad, TrackerOptions{}, sim);
      const TrajectoryError e = CompareTrajectories(record.reference, record.flown);
      std::printf("path %d  %.2f m/s  APE max %.3f rmse %.3f  RPE max %.3f rmse %.3f  (peak %.2f m/s)\n", p + 1, speed,
                  e.ape_max, e.ape_rmse, e.rpe_max, e.rpe_rmse, record.max_speed);
      rows.push_back({{"path", p + 1},
                      {"velocity", speed},
                      {"ape_max", e.ape_max},
                      {"ape_rmse", e.ape_rmse},
                      {"rpe_max", e.rpe_max},
                      {"rpe_rmse", e.rpe_rmse},
                      {"peak_speed", record.max_speed},
                      {"duration", traj.Duration()},
                      {"length", stats.length}});
    }
  return rows;
}


}  // namespace
}  // namespace mavis

int main(int argc, char** argv) {
  using namespace mavis;
  const std::string out = argc > 1 ? argv[1] : std::string(MAVIS_SOURCE_DIR) + "/benchmarks/results/planning.json";
  nlohmann::json result;
  result["machine"] = {{"cpu", CpuModel()},
                       {"cores", std::thread::hardware_concurrency()},
                       {"threads_used", 1},
                       {"load_average_start", LoadAverage()}};
  if (!std::getenv("MAVIS_SKIP_TABLE")) result["planning_table"] = PaperTable(200);
  if (std::getenv("MAVIS_ONLY_TABLE")) return 0;
  if (const char* only = std::getenv("MAVIS_ONLY_MAP")) {  // one map's pairs, nothing written: cluttered, tunnel, paper, tunnel_preset
    const std::string name = only;
    RandomPairs(name == "cluttered" ? ClutteredHall() : name == "tunnel" ? NarrowTunnel() : SiteMap(name == "paper" ? "paper" : "tunnel"),
                100, name == "cluttered" ? 1 : name == "tunnel" ? 2 : 3);
    return 0;
  }
  result["random_pairs"] = {RandomPairs(ClutteredHall(), 100, 1), RandomPairs(NarrowTunnel(), 100, 2)};
  for (const char* preset : {"paper", "tunnel"}) result["random_pairs"].push_back(RandomPairs(SiteMap(preset), 100, 3));
  result["tracking"] = Tracking();
  result["machine"]["load_average_end"] = LoadAverage();
  WriteFileAtomic(out, result.dump(2) + "\n");
  std::printf("wrote %s\n", out.c_str());
  return 0;
}
