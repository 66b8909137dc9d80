#include "flight/mission/plan_stage.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/stats.h"
#include "datasets/point_cloud.h"
#include "datasets/mesh_sampling.h"
#include "datasets/tum.h"
#include "flight/planning/astar.h"
#include "flight/planning/exploration.h"

namespace mavis {

void PlanOptions::Check() const {
  scan.Check();
  hidden_views.Check();
  MAVIS_CHECK_INPUT(resolution > 0, "plan: resolution must be positive, got {}", resolution);
  MAVIS_CHECK_INPUT(inflation >= 0, "plan: inflation must be >= 0, got {}", inflation);
  MAVIS_CHECK_INPUT(transit_speed > 0 && scan_speed > 0, "plan: transit_speed and scan_speed must be positive ({}, {})",
                    transit_speed, scan_speed);
  MAVIS_CHECK_INPUT(yaw_rate > 0 && std::isfinite(yaw_rate), "plan: yaw_rate must be positive, got {}", yaw_rate);
}

void SafeBand(const std::vector<SiteInstance>& instances, double z_min, double z_max, const ScanPathOptions& options,
              double* h_min, double* h_max) {
  double ground = z_min, roof = z_max;
  bool has_ground = false, has_roof = false;
  for (const SiteInstance& i : instances) {
    if (i.label == Label::kGround) ground = has_ground ? std::max(ground, i.bbox_max.z()) : i.bbox_max.z(), has_ground = true;
    if (i.label == Label::kRoof) roof = has_roof ? std::min(roof, i.bbox_min.z()) : i.bbox_min.z(), has_roof = true;
  }
  *h_min = ground + options.ground_margin;
  *h_max = roof - options.roof_margin;
  MAVIS_CHECK_INPUT(*h_max >= *h_min, "plan: no safe flight band: ground {:.2f} m + {:.2f} > roof {:.2f} m − {:.2f}",
                    ground, options.ground_margin, roof, options.roof_margin);
}

namespace {

// The height of a floor or roof from its points' heights: the q-quantile of those within
// kSurfaceSlab of their median. What the segmentation merged into the surface but hangs below
// the roof or stands on the floor (pipes, lights, crates) is left out: it is an obstacle, which
// the world model keeps the drone away from, not the surface that bounds the band.
constexpr double kSurfaceSlab = 0.15;  // m, well above the map's noise on a plane
double SurfaceLevel(std::vector<double> z, double q) {
  const double median = Quantile(z, 0.5);
  std::erase_if(z, [&](double v) { return std::abs(v - median) > kSurfaceSlab; });
  return Quantile(std::move(z), q);
}

}  // namespace

void LocalSafeBand(const SiteInstance& instance, double reach, const std::vector<SiteInstance>& instances,
                   const std::map<int, std::vector<Eigen::Vector3d>>& instance_points, const ScanPathOptions& options,
                   double* h_min, double* h_max) {
  const Eigen::Vector2d lo = instance.bbox_min.head<2>().array() - reach;
  const Eigen::Vector2d hi = instance.bbox_max.head<2>().array() + reach;
  std::vector<double> ground, roof;
  for (const SiteInstance& i : instances) {
    if (i.label != Label::kGround && i.label != Label::kRoof) continue;
    const auto it = instance_points.find(i.id);
    if (it == instance_points.end()) continue;
    for (const Eigen::Vector3d& p : it->second)
      if ((p.head<2>().array() >= lo.array()).all() && (p.head<2>().array() <= hi.array()).all())
        (i.label == Label::kGround ? ground : roof).push_back(p.z());
  }
  const double low = ground.empty() ? *h_min : SurfaceLevel(std::move(ground), 0.98) + options.ground_margin;
  const double high = roof.empty() ? *h_max : SurfaceLevel(std::move(roof), 0.02) - options.roof_margin;
  // Widen only: the global band, from the instances' extents, is the most conservative one; noise on the
  // map's floor and roof points would otherwise narrow it by centimetres everywhere.
  *h_min = std::min(*h_min, low);
  *h_max = std::max(*h_max, high);
}

MissionPlan PlanMission(const std::vector<SiteInstance>& instances, const Camera& camera,
                        const std::map<int, std::vector<Eigen::Vector3d>>& instance_points, const VoxelMap& world,
                        const std::vector<Eigen::Vector3d>& map_points, double z_min, double z_max,
                        const PlanOptions& options) {
  options.Check();
  camera.Check("plan: camera");
  MissionPlan plan;
  plan.fov = FovFromIntrinsics(camera);
  SafeBand(instances, z_min, z_max, options.scan, &plan.h_min, &plan.h_max);
  std::vector<InstancePlan> todo;
  // Scan paths lie within D·(1 + edge_stretch) of an instance, exploration goals a little farther.
  const double reach = ShootingDistance(camera, options.scan) * (1.0 + options.scan.edge_stretch) + 0.5;
  for (const SiteInstance& instance : instances) {
    InstancePlan p;
    p.instance = instance;
    p.h_min = plan.h_min, p.h_max = plan.h_max;
    LocalSafeBand(instance, reach, instances, instance_points, options.scan, &p.h_min, &p.h_max);
    if (instance.label == Label::kColumn) {
      p.path = ColumnSpiral(instance, camera, p.h_min, p.h_max, options.scan);
    } else if (instance.label == Label::kWall) {
      static const std::vector<Eigen::Vector3d> kNone;
      const auto it = instance_points.find(instance.id);
      p.path = WallCoverage(instance, it == instance_points.end() ? kNone : it->second, camera, p.h_min, p.h_max,
                            options.scan);
    } else {
      continue;
    }
    todo.push_back(std::move(p));
  }
  if (todo.empty()) return plan;
  std::vector<Eigen::Vector3d> entries;
  for (const InstancePlan& p : todo) entries.push_back(p.path.waypoints.front().position);
  const Eigen::Vector3d start = options.has_start ? options.start : entries.front();
  AStar astar;
  Eigen::Vector3d at = start;
  for (int index : TourOrder(start, entries)) {
    InstancePlan p = std::move(todo[index]);
    // Columns: begin the spiral at the bearing we arrive from, so the transit is short.
    if (p.instance.label == Label::kColumn) {
      const Eigen::Vector2d from = at.head<2>() - p.instance.centre.head<2>();
      if (from.norm() > 1e-6)
        p.path = ColumnSpiral(p.instance, camera, p.h_min, p.h_max, options.scan, std::atan2(from.y(), from.x()));
    }
    if (world.size() > 0) {
      CheckAndReplan(world, &p.path, &astar, {}, &p.replan_moved, &p.replan_dropped);
      const auto it = instance_points.find(p.instance.id);
      if (p.instance.label == Label::kWall && it != instance_points.end() && !p.path.waypoints.empty()) {
        p.hidden_views = AddHiddenViews(world, p.instance, it->second, map_points, plan.fov, p.h_min, p.h_max,
                                        &p.path, options.hidden_views, &p.hidden_samples, &p.hidden_recovered);
        // The new views are free; their legs may need detours.
        if (p.hidden_views > 0) CheckAndReplan(world, &p.path, &astar);
      }
    }
    if (p.path.waypoints.empty()) continue;
    const Eigen::Vector3d entry = p.path.waypoints.front().position;
    p.transit = {at, entry};
    if (world.size() > 0 && world.SegmentBlocked(at, entry)) {
      const AStarResult leg = astar.Search(world, at, entry);
      p.transit_found = leg.found;
      if (leg.found) p.transit = ShortcutPath(world, leg.path);
    }
    for (std::size_t i = 1; i < p.transit.size(); ++i) p.transit_length += (p.transit[i] - p.transit[i - 1]).norm();
    plan.transit_length += p.transit_length;
    plan.scan_length += p.path.Length();
    at = p.path.waypoints.back().position;
    plan.instances.push_back(std::move(p));
  }
  return plan;
}

LabelledCloud LoadPriorMap(const std::filesystem::path& site_dir, const std::filesystem::path& map_file) {
  std::filesystem::path file = map_file;
  if (file.empty() && std::filesystem::exists(site_dir.parent_path() / "survey" / "map.ply"))
    file = site_dir.parent_path() / "survey" / "map.ply";
  if (!file.empty()) {
    MAVIS_CHECK_INPUT(std::filesystem::exists(file), "prior map: {} does not exist", file.string());
    LabelledCloud cloud = ReadCloud(file);
    spdlog::info("prior map {} ({} points)", file.string(), cloud.size());
    return cloud;
  }
  MeshSamplingOptions sampling;
  sampling.density = 400.0;
  LabelledCloud cloud = SampleSite(ReadSite(site_dir), sampling);
  spdlog::info("no prior map, sampled {} points on the site mesh", cloud.size());
  return cloud;
}

nlohmann::json PlanToJson(const MissionPlan& plan, const Camera& camera, const PlanOptions& options) {
  nlohmann::json j;
  j["version"] = 1;
  j["camera"] = {{"width", camera.width}, {"height", camera.height}, {"fx", camera.fx()}, {"fy", camera.fy()},
                 {"cx", camera.cx()}, {"cy", camera.cy()}};
  j["fov_deg"] = {{"theta_x", plan.fov.theta_x * 180 / M_PI}, {"theta_y", plan.fov.theta_y * 180 / M_PI}};
  j["safe_band"] = {plan.h_min, plan.h_max};
  j["parameters"] = {{"gsd_mm_per_px", options.scan.gsd_mm_per_px},
                     {"shooting_distance", options.scan.shooting_distance},
                     {"overlap_turns", options.scan.overlap_turns},
                     {"overlap_strips", options.scan.overlap_strips},
                     {"ground_margin", options.scan.ground_margin},
                     {"roof_margin", options.scan.roof_margin},
                     {"resolution", options.resolution},
                     {"inflation", options.inflation},
                     {"transit_speed", options.transit_speed},
                     {"scan_speed", options.scan_speed}};
  nlohmann::json order = nlohmann::json::array();
  for (const InstancePlan& p : plan.instances) {
    nlohmann::json transit = nlohmann::json::array();
    for (const auto& q : p.transit) transit.push_back({q.x(), q.y(), q.z()});
    order.push_back({{"id", p.instance.id},
                     {"class", LabelName(p.instance.label)},
                     {"path", "paths/" + std::to_string(p.instance.id) + ".tum"},
                     {"D", p.path.distance},
                     {"safe_band", {p.h_min, p.h_max}},
                     {"footprint", {p.path.footprint.width, p.path.footprint.height}},
                     {"turns", p.path.turns},
                     {"per_turn", p.path.per_turn},
                     {"waypoints", p.path.waypoints.size()},
                     {"scan_length", p.path.Length()},
                     {"transit_length", p.transit_length},
                     {"transit_found", p.transit_found},
                     {"check_and_replan", {{"moved", p.replan_moved}, {"dropped", p.replan_dropped}}},
                     {"hidden_views", {{"added", p.hidden_views}, {"hidden_samples", p.hidden_samples},
                                       {"recovered", p.hidden_recovered}}},
                     {"transit", transit},
                     {"instance", InstanceToJson(p.instance)}});
  }
  j["order"] = order;
  j["scan_length"] = plan.scan_length;
  j["transit_length"] = plan.transit_length;
  return j;
}

void WritePlan(const MissionPlan& plan, const Camera& camera, const PlanOptions& options,
               const std::filesystem::path& out_dir) {
  StagingDir staging(out_dir);
  std::filesystem::create_directories(staging.path() / "paths");
  for (const InstancePlan& p : plan.instances) {
    std::vector<TimedPose> poses;
    double t = 0.0;
    for (std::size_t i = 0; i < p.path.waypoints.size(); ++i) {
      const ScanWaypoint& w = p.path.waypoints[i];
      if (i > 0) {
        // The slower of moving and turning: two views from one spot (hidden views at ±35°)
        // get distinct times, as a TUM file needs, and so does a repeated waypoint (1 ms).
        const ScanWaypoint& prev = p.path.waypoints[i - 1];
        const double turn = std::abs(std::remainder(w.yaw - prev.yaw, 2 * std::numbers::pi));
        t += std::max({(w.position - prev.position).norm() / options.scan_speed, turn / options.yaw_rate, 1e-3});
      }
      poses.push_back({t, Rigid3d(CameraRotationFromYaw(w.yaw), w.position)});
    }
    WriteTum(staging.path() / "paths" / (std::to_string(p.instance.id) + ".tum"), poses);
  }
  WriteFileAtomic(staging.path() / "plan.json", PlanToJson(plan, camera, options).dump(2) + "\n");
  staging.Commit();
}

const SiteInstance* MatchSiteInstance(const std::vector<SiteInstance>& site_instances, const SiteInstance& detected,
                                      double max_distance) {
  const SiteInstance* best = nullptr;
  double best_d = max_distance;
  for (const SiteInstance& i : site_instances) {
    const double d = (i.centre - detected.centre).head<2>().norm();
    if (i.label == detected.label && d < best_d) best_d = d, best = &i;
  }
  return best;
}

std::vector<SiteInstance> ReadInstancesFile(const std::filesystem::path& file) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ReadTextFile(file));
  } catch (const nlohmann::json::exception& e) {
    ThrowInput("{}: not valid JSON ({})", file.string(), e.what());
  }
  MAVIS_CHECK_INPUT(j.contains("instances") && j["instances"].is_array(), "{}: missing array 'instances'",
                    file.string());
  std::vector<SiteInstance> out;
  for (std::size_t i = 0; i < j["instances"].size(); ++i)
    out.push_back(InstanceFromJson(j["instances"][i], file.string() + ": instances[" + std::to_string(i) + "]"));
  return out;
}

VoxelMap PriorWorldModel(const std::vector<Eigen::Vector3d>& points, double resolution, double inflation) {
  VoxelMap world = BuildWorldModel(points, resolution, inflation);
  world.CloseAtExtent();
  return world;
}

nlohmann::json PlanFromFiles(const PlanOptions& options, const Camera& camera, const std::filesystem::path& site_dir,
                             const std::filesystem::path& instances_file, const std::filesystem::path& map_file,
                             const std::filesystem::path& out_dir) {
  options.Check();
  const std::vector<SiteInstance> instances = ReadInstancesFile(instances_file);
  const LabelledCloud cloud = LoadPriorMap(site_dir, map_file);
  // Wall points per instance: the segmentation beside the instances file, else the map's ids.
  LabelledCloud segments;
  const std::filesystem::path segments_file = instances_file.parent_path() / "segments.ply";
  if (std::filesystem::exists(segments_file)) segments = ReadCloud(segments_file);
  const LabelledCloud& labelled = segments.has_instances() ? segments : cloud;
  std::map<int, std::vector<Eigen::Vector3d>> instance_points;
  if (labelled.has_instances())
    for (std::size_t i = 0; i < labelled.size(); ++i)
      if (labelled.instance[i] >= 0) instance_points[labelled.instance[i]].push_back(labelled.points[i].cast<double>());
  std::vector<Eigen::Vector3d> points;
  points.reserve(cloud.size());
  double z_min = std::numeric_limits<double>::infinity(), z_max = -z_min;
  for (const auto& p : cloud.points) {
    points.push_back(p.cast<double>());
    z_min = std::min(z_min, points.back().z());
    z_max = std::max(z_max, points.back().z());
  }
  MAVIS_CHECK_INPUT(!points.empty(), "plan: the prior map has no points");
  const VoxelMap world = PriorWorldModel(points, options.resolution, options.inflation);
  const MissionPlan plan = PlanMission(instances, camera, instance_points, world, points, z_min, z_max, options);
  MAVIS_CHECK_INPUT(!plan.instances.empty(), "{}: no column or wall instances to plan for", instances_file.string());
  WritePlan(plan, camera, options, out_dir);
  spdlog::info("plan: {} instances, scan {:.1f} m, transit {:.1f} m, D {:.2f} m -> {}", plan.instances.size(),
               plan.scan_length, plan.transit_length, plan.instances.front().path.distance, out_dir.string());
  return {{"instances", plan.instances.size()},
          {"scan_m", plan.scan_length},
          {"transit_m", plan.transit_length},
          {"distance_m", plan.instances.front().path.distance}};
}

}  // namespace mavis
