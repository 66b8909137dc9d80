#include "flight/mission/fly.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <random>

#include <spdlog/spdlog.h>

#include "capture/lidar.h"
#include "capture/rig.h"
#include "core/error.h"
#include "core/fs.h"
#include "core/log.h"
#include "core/stats.h"
#include "datasets/capture_log.h"
#include "datasets/point_cloud.h"
#include "datasets/site.h"
#include "datasets/tum.h"
#include "flight/control/flight_sim.h"
#include "flight/mission/plan_stage.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

double WrapAngle(double a) { return std::remainder(a, 2 * M_PI); }


// One instance of plan.json with its scan path (camera poses of paths/<id>.tum).
struct PlannedScan {
  SiteInstance instance;
  double distance = 0.0;
  double h_min = 0.0, h_max = 0.0;  // its safe band (plan.json before version 3 of the stage: the global one)
  ScanPath path;
  Eigen::Vector3d transit_start = Eigen::Vector3d::Zero();
  bool has_transit_start = false;
};

struct PlanFile {
  double h_min = 0.0, h_max = 0.0;
  double fx = 0.0;
  int width = 0, height = 0;
  std::vector<PlannedScan> scans;
};

PlanFile ReadPlanFile(const fs::path& plan_dir, const Site& site) {
  const fs::path file = plan_dir / "plan.json";
  MAVIS_CHECK_INPUT(fs::is_regular_file(file), "{}: missing plan.json (run `mavis plan`)", plan_dir.string());
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ReadTextFile(file));
  } catch (const nlohmann::json::exception& e) {
    ThrowInput("{}: not valid JSON ({})", file.string(), e.what());
  }
  PlanFile plan;
  try {
    plan.h_min = j.at("safe_band").at(0).get<double>();
    plan.h_max = j.at("safe_band").at(1).get<double>();
    plan.fx = j.at("camera").at("fx").get<double>();
    plan.width = j.at("camera").at("width").get<int>();
    plan.height = j.at("camera").at("height").get<int>();
    for (const nlohmann::json& o : j.at("order")) {
      PlannedScan s;
      const int id = o.at("id").get<int>();
      const std::string where = fmt::format("{}: order id {}", file.string(), id);
      if (o.contains("instance")) {
        s.instance = InstanceFromJson(o["instance"], where);
      } else {
        const auto it = std::find_if(site.instances.begin(), site.instances.end(),
                                     [id](const SiteInstance& i) { return i.id == id; });
        MAVIS_CHECK_INPUT(it != site.instances.end(), "{}: no such instance in site.json", where);
        s.instance = *it;
      }
      s.distance = o.at("D").get<double>();
      s.h_min = o.contains("safe_band") ? o["safe_band"].at(0).get<double>() : plan.h_min;
      s.h_max = o.contains("safe_band") ? o["safe_band"].at(1).get<double>() : plan.h_max;
      if (o.contains("footprint"))
        s.path.footprint = {o["footprint"].at(0).get<double>(), o["footprint"].at(1).get<double>()};
      const auto& transit = o.at("transit");
      if (!transit.empty()) {
        s.transit_start = Eigen::Vector3d(transit[0].at(0).get<double>(), transit[0].at(1).get<double>(),
                                          transit[0].at(2).get<double>());
        s.has_transit_start = true;
      }
      const fs::path path_file = ResolveInside(plan_dir, o.at("path").get<std::string>(), where + ": path");
      s.path.instance = s.instance.id;
      s.path.distance = s.distance;
      for (const TimedPose& p : ReadTum(path_file)) {
        const Eigen::Vector3d z = p.pose.rotation * Eigen::Vector3d::UnitZ();
        s.path.waypoints.push_back({p.pose.translation, std::atan2(z.y(), z.x())});
      }
      MAVIS_CHECK_INPUT(!s.path.waypoints.empty(), "{}: empty scan path", path_file.string());
      plan.scans.push_back(std::move(s));
    }
  } catch (const nlohmann::json::exception& e) {
    ThrowInput("{}: {}", file.string(), e.what());
  }
  return plan;
}

// Distance from `p` to the nearest blocked voxel (metres, searched up to 0.5 m; 0 when `p` is blocked).
double VoxelClearance(const VoxelMap& map, const Eigen::Vector3d& p) {
  const double r = map.resolution();
  const int k = static_cast<int>(std::ceil(0.5 / r));
  double best = 0.5;
  for (int x = -k; x <= k; ++x)
    for (int y = -k; y <= k; ++y)
      for (int z = -k; z <= k; ++z) {
        const double d = r * std::sqrt(static_cast<double>(x * x + y * y + z * z));
        if (d < best && map.Blocked(Eigen::Vector3d(p + r * Eigen::Vector3d(x, y, z)))) best = d;
      }
  return best;
}

// A rest-to-rest spline along the polyline `points` (collinear control points on each straight piece,
// so the curve stays on the polyline), its Δt stretched until velocity, acceleration and jerk are
// within the limits. The fallback for legs the optimiser fails on: short legs between points one voxel
// from the inflation, where its curve grazes a corner the straight line misses.
UniformBspline PolylineSpline(const std::vector<Eigen::Vector3d>& points, const TrajectoryOptions& o) {
  const double spacing = 0.1;
  std::vector<Eigen::Vector3d> q(3, points.front());
  for (std::size_t i = 1; i < points.size(); ++i) {
    const Eigen::Vector3d& a = points[i - 1];
    const Eigen::Vector3d& b = points[i];
    const int k = std::max(1, static_cast<int>(std::ceil((b - a).norm() / spacing)));
    for (int j = 1; j <= k; ++j) q.push_back(a + (b - a) * (static_cast<double>(j) / k));
    if (i + 1 < points.size()) q.push_back(b);  // a corner: the curve comes to rest on it
  }
  q.push_back(points.back());
  q.push_back(points.back());
  double dt = spacing / o.max_velocity;
  for (int k = 0; k < 8; ++k) {
    const Eigen::Vector3d m = UniformBspline(q, dt).MaxDerivatives();
    const double ratio = std::max({m[0] / o.max_velocity, std::sqrt(m[1] / o.max_acceleration),
                                   std::cbrt(m[2] / o.max_jerk)});
    if (ratio <= 1.0) break;
    dt *= ratio * 1.01;
  }
  return UniformBspline(q, dt);
}

// The yaw that points the camera at the instance from `p`: columns, the axis; walls, −normal.
double FacingYaw(const SiteInstance& instance, const Eigen::Vector3d& p) {
  if (instance.label == Label::kWall) return std::atan2(-instance.normal.y(), -instance.normal.x());
  const Eigen::Vector2d d = instance.centre.head<2>() - p.head<2>();
  return d.norm() > 1e-6 ? std::atan2(d.y(), d.x()) : 0.0;
}

// The closed loop: tracker and quadrotor stepped at the model's rate across all segments, the
// reference and the flown body recorded at record_rate.
class MissionSim {
 public:
  MissionSim(const FlyOptions& o, const Eigen::Vector3d& start, double yaw)
      : options_(o), quad_(o.quadrotor), tracker_(o.tracker), yaw_ref_(yaw), end_(start) {
    quad_.Reset(start, yaw);
    record_every_ = std::max(1, static_cast<int>(std::lround(o.quadrotor.rate / o.record_rate)));
  }

  double time() const { return step_ / options_.quadrotor.rate; }
  const Eigen::Vector3d& end() const { return end_; }  // where the reference rests
  const std::vector<double>& times() const { return times_; }
  const std::vector<Rigid3d>& flown() const { return flown_; }
  const std::vector<Rigid3d>& reference() const { return reference_; }
  double max_speed() const { return max_speed_; }

  // Flies `spline`, then hovers at its end until the yaw has turned to `desired_yaw` there
  // (at most `max_settle` seconds, at least `min_settle`) and then `hold` seconds more.
  void Fly(const UniformBspline& spline, const std::function<double(const Eigen::Vector3d&)>& desired_yaw,
           double min_settle = 0.3, double max_settle = 6.0, double hold = 0.0) {
    const double rate = options_.quadrotor.rate, duration = spline.Duration();
    const double lead = options_.quadrotor.attitude_time_constant;
    double settled = -1.0;  // when the yaw was reached at the end
    for (int k = 0;; ++k) {
      const double t = k / rate;
      ReferenceState ref;
      spline.Evaluate(std::min(t, duration), &ref.position, &ref.velocity, &ref.acceleration);
      const double want = desired_yaw(ref.position);
      const double turn = WrapAngle(want - yaw_ref_);
      const double max_turn = options_.max_yaw_rate / rate;
      yaw_ref_ = WrapAngle(yaw_ref_ + std::clamp(turn, -max_turn, max_turn));
      ref.yaw = yaw_ref_;
      if (settled < 0 && t > duration + min_settle && (std::abs(turn) < 1e-3 || t > duration + max_settle))
        settled = t;
      if (settled >= 0 && t >= settled + hold) break;
      Eigen::Vector3d ff;
      Eigen::Vector3d p_ahead;
      spline.Evaluate(std::min(t + lead, duration), &p_ahead, nullptr, &ff);
      if (step_ % record_every_ == 0) {
        times_.push_back(time());
        reference_.push_back(Rigid3d(ReferenceAttitude(ref, options_.quadrotor.gravity), ref.position));
        flown_.push_back(Rigid3d(quad_.state().Attitude(), quad_.state().position));
      }
      quad_.Step(tracker_.Command(quad_.state(), ref, ff));
      ++step_;
      max_speed_ = std::max(max_speed_, quad_.state().velocity.norm());
      end_ = ref.position;
    }
  }

 private:
  const FlyOptions& options_;
  Quadrotor quad_;
  Tracker tracker_;
  double yaw_ref_;
  Eigen::Vector3d end_;
  long step_ = 0;
  int record_every_ = 1;
  std::vector<double> times_;
  std::vector<Rigid3d> flown_, reference_;
  double max_speed_ = 0.0;
};

struct PlannerLog {
  std::vector<double> ms;
  int failures = 0, rebounds = 0;
  int fallbacks = 0, unreachable = 0;  // failures flown as a polyline / with no route at all
  void AddFallback(bool flown) { ++(flown ? fallbacks : unreachable); }
  double max_velocity_ratio = 0.0, max_acceleration_ratio = 0.0;
  void Add(bool ok, const TrajectoryStats& s, const TrajectoryOptions& o) {
    ms.push_back(s.t_generate_ms + s.t_optimize_ms + s.t_astar_ms);
    if (!ok) {
      ++failures;
      return;
    }
    rebounds += s.rebounds;
    max_velocity_ratio = std::max(max_velocity_ratio, s.max_derivatives.x() / o.max_velocity);
    max_acceleration_ratio = std::max(max_acceleration_ratio, s.max_derivatives.y() / o.max_acceleration);
  }
  nlohmann::json ToJson() const {
    return {{"plans", ms.size()},
            {"failures", failures},
            {"fallbacks", fallbacks},
            {"unreachable", unreachable},
            {"median_ms", Quantile(ms, 0.5)},
            {"max_ms", ms.empty() ? 0.0 : *std::max_element(ms.begin(), ms.end())},
            {"rebounds", rebounds},
            {"max_velocity_ratio", max_velocity_ratio},
            {"max_acceleration_ratio", max_acceleration_ratio}};
  }
};

// Surface samples of a column's sides or a wall's face towards `face` (site mesh faces of `instance`).
struct SurfaceSamples {
  std::vector<Eigen::Vector3d> points, normals;
};

SurfaceSamples SampleInstanceSurface(const SiteMesh& mesh, const SiteInstance& instance, const Eigen::Vector3d& face,
                                     double density, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  SurfaceSamples out;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    if (mesh.face_instance[f] != instance.id) continue;
    const Eigen::Vector3d a = mesh.vertices[mesh.faces[f][0]].cast<double>();
    const Eigen::Vector3d b = mesh.vertices[mesh.faces[f][1]].cast<double>();
    const Eigen::Vector3d c = mesh.vertices[mesh.faces[f][2]].cast<double>();
    const Eigen::Vector3d cross = (b - a).cross(c - a);
    const double area = 0.5 * cross.norm();
    if (area < 1e-9) continue;
    const Eigen::Vector3d n = cross.normalized();
    if (instance.label == Label::kWall ? n.dot(face.normalized()) < 0.7 : std::abs(n.z()) > 0.5) continue;
    // Stochastic rounding keeps the expected count exact for small faces.
    const double expected = area * density;
    int count = static_cast<int>(expected);
    if (uniform(rng) < expected - count) ++count;
    for (int k = 0; k < count; ++k) {
      double u = uniform(rng), v = uniform(rng);
      if (u + v > 1) u = 1 - u, v = 1 - v;
      out.points.push_back(a + u * (b - a) + v * (c - a));
      out.normals.push_back(n);
    }
  }
  return out;
}

// Drops the samples on faces that lie inside another solid (a pilaster's back against its wall, a
// column's top inside a roof beam): not surface anyone could see. Such a sample's ray along its
// normal leaves through a face that points the same way (the inside of the other solid).
void DropEmbeddedSamples(const SiteMesh& mesh, const SiteRaycaster& raycaster, SurfaceSamples* samples) {
  const std::size_t n = samples->points.size();
  std::vector<Eigen::Vector3f> origins(n), directions(n);
  for (std::size_t i = 0; i < n; ++i) {
    directions[i] = samples->normals[i].cast<float>();
    origins[i] = (samples->points[i] + 0.002 * samples->normals[i]).cast<float>();
  }
  std::vector<float> distance(n);
  std::vector<std::uint32_t> face(n);
  raycaster.Intersect(n, origins.data(), directions.data(), 0.0f, 1.0f, distance.data(), face.data());
  SurfaceSamples kept;
  for (std::size_t i = 0; i < n; ++i) {
    if (face[i] != kNoHit) {
      const auto& f = mesh.faces[face[i]];
      const Eigen::Vector3f a = mesh.vertices[f[0]], b = mesh.vertices[f[1]], c = mesh.vertices[f[2]];
      if ((b - a).cross(c - a).dot(directions[i]) > 0) continue;
    }
    kept.points.push_back(samples->points[i]);
    kept.normals.push_back(samples->normals[i]);
  }
  *samples = std::move(kept);
}

// Per ray, 1 when it reaches `range` (within 2 cm) before the mesh: its end point is not occluded.
// `distance` and `face` are scratch buffers kept by the caller across batches.
void Unoccluded(const SiteRaycaster& raycaster, const std::vector<Eigen::Vector3f>& origins,
                const std::vector<Eigen::Vector3f>& directions, const std::vector<float>& range,
                std::vector<float>* distance, std::vector<std::uint32_t>* face, std::vector<std::uint8_t>* visible) {
  distance->resize(origins.size());
  face->resize(origins.size());
  raycaster.Intersect(origins.size(), origins.data(), directions.data(), 0.0f, std::numeric_limits<float>::infinity(),
                      distance->data(), face->data());
  visible->resize(origins.size());
  for (std::size_t k = 0; k < origins.size(); ++k) (*visible)[k] = (*distance)[k] >= range[k] - 0.02f;
}

// Per sample, 1 when at least one of the frames (cam poses) sees it within `max_depth`.
std::vector<std::uint8_t> Coverage(const SurfaceSamples& s, const Camera& camera,
                                   const std::vector<Rigid3d>& world_from_cams, double max_depth,
                                   const SiteRaycaster& raycaster) {
  std::vector<std::uint8_t> seen(s.points.size(), 0);
  std::vector<Eigen::Vector3f> origins, directions;
  std::vector<float> distance, range;
  std::vector<std::uint32_t> face, candidates;
  std::vector<std::uint8_t> visible;
  for (const Rigid3d& world_from_cam : world_from_cams) {
    const Rigid3d cam_from_world = world_from_cam.Inverse();
    const Eigen::Vector3d centre = world_from_cam.translation;
    origins.clear(), directions.clear(), range.clear(), candidates.clear();
    for (std::size_t i = 0; i < s.points.size(); ++i) {
      if (seen[i]) continue;
      const Eigen::Vector3d x = cam_from_world.rotation * s.points[i] + cam_from_world.translation;
      if (x.z() < 0.05 || x.z() > max_depth) continue;
      if (s.normals[i].dot(centre - s.points[i]) <= 0) continue;
      const Eigen::Vector2d px = camera.ImgFromCam(x);
      if (!(px.x() >= 0 && px.y() >= 0 && px.x() <= camera.width - 1 && px.y() <= camera.height - 1)) continue;
      const Eigen::Vector3d d = s.points[i] - centre;
      origins.push_back(centre.cast<float>());
      directions.push_back(d.normalized().cast<float>());
      range.push_back(static_cast<float>(d.norm()));
      candidates.push_back(static_cast<std::uint32_t>(i));
    }
    if (candidates.empty()) continue;
    Unoccluded(raycaster, origins, directions, range, &distance, &face, &visible);
    for (std::size_t k = 0; k < candidates.size(); ++k)
      if (visible[k]) seen[candidates[k]] = 1;
  }
  return seen;
}

// Marks (in `observable`) the unseen samples that some camera could see at the target GSD: a
// centre in free space of the world model within the safe band, at a horizontal distance
// h ≤ max_depth in front of the sample (bearings within ±60° of its normal), the sample within
// the vertical half field of view of the level camera (tan_half_fov_y) and unoccluded. The rest
// is hidden by clutter (behind it, or under it below the band) from every place the drone may fly.
void MarkObservable(const SurfaceSamples& s, const std::vector<std::uint8_t>& seen, const VoxelMap& world,
                    double h_min, double h_max, double max_depth, double tan_half_fov_y,
                    const SiteRaycaster& raycaster, std::vector<std::uint8_t>* observable) {
  *observable = seen;
  const double limit = 0.95 * tan_half_fov_y;  // a little inside the image edge
  std::vector<Eigen::Vector3f> origins, directions;
  std::vector<float> range, distance;
  std::vector<std::uint32_t> face;
  std::vector<std::uint8_t> visible;
  for (std::size_t i = 0; i < s.points.size(); ++i) {
    if (seen[i]) continue;
    const Eigen::Vector3d& p = s.points[i];
    Eigen::Vector2d n2 = s.normals[i].head<2>();
    if (n2.norm() < 1e-6) continue;
    n2.normalize();
    origins.clear(), directions.clear(), range.clear();
    for (double h : {0.5, 0.8, 1.1, 1.4, 0.97 * max_depth})
      for (int k = -4; k <= 4; ++k) {
        const double a = k * M_PI / 12;
        const Eigen::Vector2d d = Eigen::Rotation2Dd(a) * n2;
        const double z_lo = std::max(h_min, p.z() - limit * h), z_hi = std::min(h_max, p.z() + limit * h);
        for (double z = z_lo; z <= z_hi + 1e-9; z += 0.1) {
          const Eigen::Vector3d c(p.x() + h * d.x(), p.y() + h * d.y(), z);
          if (s.normals[i].dot(c - p) <= 0 || world.Blocked(c)) continue;
          origins.push_back(c.cast<float>());
          directions.push_back((p - c).normalized().cast<float>());
          range.push_back(static_cast<float>((p - c).norm()));
        }
      }
    if (origins.empty()) continue;
    Unoccluded(raycaster, origins, directions, range, &distance, &face, &visible);
    if (std::find(visible.begin(), visible.end(), 1) != visible.end()) (*observable)[i] = 1;
  }
}

nlohmann::json ErrorJson(const TrajectoryError& e) {
  return {{"ape_rmse", e.ape_rmse}, {"ape_max", e.ape_max}, {"rpe_rmse", e.rpe_rmse}, {"rpe_max", e.rpe_max}};
}

}  // namespace

void FlyOptions::Check() const {
  MAVIS_CHECK_INPUT(camera_scale > 0 && camera_scale <= 4, "fly: camera_scale must be in (0, 4], got {}", camera_scale);
  MAVIS_CHECK_INPUT(max_instances >= 0, "fly: max_instances must be >= 0, got {}", max_instances);
  for (const std::string& c : classes)
    MAVIS_CHECK_INPUT(c == "column" || c == "wall", "fly: classes must be 'column' or 'wall', got '{}'", c);
  MAVIS_CHECK_INPUT(transit_speed > 0 && scan_speed > 0, "fly: transit_speed and scan_speed must be positive ({}, {})",
                    transit_speed, scan_speed);
  MAVIS_CHECK_INPUT(max_yaw_rate > 0, "fly: max_yaw_rate must be positive, got {}", max_yaw_rate);
  MAVIS_CHECK_INPUT(inflation >= 0, "fly: inflation must be >= 0, got {}", inflation);
  MAVIS_CHECK_INPUT(max_exploration_attempts >= 0, "fly: max_exploration_attempts must be >= 0, got {}",
                    max_exploration_attempts);
  MAVIS_CHECK_INPUT(lidar_ray_stride >= 1, "fly: lidar_ray_stride must be >= 1, got {}", lidar_ray_stride);
  MAVIS_CHECK_INPUT(scan_lidar_period >= 0, "fly: scan_lidar_period must be >= 0, got {}", scan_lidar_period);
  MAVIS_CHECK_INPUT(record_rate > 0 && record_rate <= quadrotor.rate,
                    "fly: record_rate must be in (0, quadrotor rate {}], got {}", quadrotor.rate, record_rate);
  MAVIS_CHECK_INPUT(body_radius > 0, "fly: body_radius must be positive, got {}", body_radius);
  MAVIS_CHECK_INPUT(coverage_density > 0 && gsd_tolerance >= 0 && max_blur_px > 0,
                    "fly: coverage_density and max_blur_px must be positive and gsd_tolerance >= 0");
  exploration.Check();
  trajectory.Check();
  quadrotor.Check();
  tracker.Check();
}

nlohmann::json RunFly(const FlyOptions& given, const fs::path& site_dir, const fs::path& plan_dir,
                      const fs::path& out_dir) {
  given.Check();
  // One seed for the whole flight: the gusts follow the capture's seed.
  FlyOptions options = given;
  options.quadrotor.seed = given.capture.seed + 1;
  const auto wall_start = std::chrono::steady_clock::now();
  const Site site = ReadSite(site_dir);
  const PlanFile plan = ReadPlanFile(plan_dir, site);

  // The instances to fly, in the plan's order.
  std::vector<const PlannedScan*> scans;
  for (const PlannedScan& s : plan.scans) {
    if (!options.instances.empty() &&
        std::find(options.instances.begin(), options.instances.end(), s.instance.id) == options.instances.end())
      continue;
    if (!options.classes.empty() && std::find(options.classes.begin(), options.classes.end(),
                                              LabelName(s.instance.label)) == options.classes.end())
      continue;
    if (options.max_instances > 0 && static_cast<int>(scans.size()) >= options.max_instances) break;
    scans.push_back(&s);
  }
  for (int id : options.instances)
    MAVIS_CHECK_INPUT(std::any_of(scans.begin(), scans.end(), [id](const PlannedScan* s) { return s->instance.id == id; }) ||
                          options.max_instances > 0,
                      "fly: --instances: {} is not in {}", id, (plan_dir / "plan.json").string());
  MAVIS_CHECK_INPUT(!scans.empty(), "fly: no instance of {} matches the selection", (plan_dir / "plan.json").string());

  // Camera: the plan's, scaled (same field of view).
  CaptureOptions capture = options.capture;
  if (capture.width <= 0 || capture.height <= 0) {
    capture.width = std::max(16, static_cast<int>(std::lround(plan.width * options.camera_scale)));
    capture.height = std::max(16, static_cast<int>(std::lround(plan.height * options.camera_scale)));
    capture.hfov_deg = 2.0 * std::atan(plan.width / (2.0 * plan.fx)) * 180.0 / M_PI;
  }
  capture.Check();

  // World model from the prior map, as the plan stage builds it.
  const LabelledCloud prior = LoadPriorMap(site_dir, options.map);
  std::vector<Eigen::Vector3d> prior_points;
  prior_points.reserve(prior.size());
  for (const auto& p : prior.points) prior_points.push_back(p.cast<double>());
  // LiDAR returns add what the prior map lacks (AddObstacles, after every frame).
  VoxelMap world = PriorWorldModel(prior_points, 0.1, options.inflation);
  VoxelMap task_map(world.resolution());

  TrajectoryOptions transit_options = options.trajectory, scan_options = options.trajectory;
  transit_options.max_velocity = options.transit_speed;
  scan_options.max_velocity = options.scan_speed;
  TrajectoryOptimizer transit_planner(transit_options), scan_planner(scan_options);
  PlannerLog transit_log, scan_log;
  AStar astar;

  LidarOptions lidar_options;
  lidar_options.seed = capture.seed;
  const Lidar lidar(site, lidar_options);
  const Rigid3d body_from_lidar = BodyFromLidar();
  const Rigid3d body_from_cam = BodyFromForwardCamera();

  const PlannedScan& first = *scans.front();
  const Eigen::Vector3d start =
      first.has_transit_start ? first.transit_start : first.path.waypoints.front().position;
  MissionSim sim(options, start, FacingYaw(first.instance, start));
  std::size_t lidar_frames_used = 0;

  // LiDAR frames over the flown samples since `from`, one every `period` seconds (at most the
  // sensor's rate), ray cast into the task map.
  auto scan_lidar = [&](std::size_t from, double period) {
    if (sim.times().size() < from + 2) return;
    std::vector<double> t(sim.times().begin() + from, sim.times().end());
    std::vector<Rigid3d> poses;
    for (std::size_t i = from; i < sim.flown().size(); ++i) poses.push_back(sim.flown()[i] * body_from_lidar);
    const Trajectory world_from_lidar(std::move(t), std::move(poses));
    const double frame_period = 1.0 / lidar_options.frame_rate;
    period = std::max(period, frame_period);
    std::vector<Eigen::Vector3d> returns, hits;
    for (double t0 = world_from_lidar.start_time(); t0 + frame_period <= world_from_lidar.end_time() + 1e-9;
         t0 += period) {
      const LidarFrame frame = lidar.Scan(world_from_lidar, t0);
      returns.clear();
      hits.clear();
      const Eigen::Vector3d origin = world_from_lidar.Sample(t0 + frame_period / 2).translation;
      for (std::size_t i = 0; i < frame.size(); i += options.lidar_ray_stride) {
        returns.push_back(world_from_lidar.Sample(frame.times[i]) * frame.points[i].cast<double>());
        if ((returns.back() - origin).norm() <= options.exploration.max_range) hits.push_back(returns.back());
      }
      UpdateTaskMap(&task_map, origin, returns, options.exploration);
      world.AddObstacles(hits, options.inflation);
      ++lidar_frames_used;
    }
  };
  // Plan&MoveToGoal from where the reference rests: the optimised trajectory, else (the optimiser failed)
  // the straight line when it is free, else the A* route (line-of-sight shortcut), as a rest-to-rest
  // polyline at the planner's speed. False when there is no route at all. A failure is described in
  // `failed` (a JSON array, optional) and counted in `log`.
  auto plan_leg = [&](TrajectoryOptimizer& planner, const TrajectoryOptions& o, PlannerLog& log,
                      const Eigen::Vector3d& goal, UniformBspline* spline, nlohmann::json* failed) {
    TrajectoryStart s;
    s.position = sim.end();
    TrajectoryStats stats;
    const bool ok = planner.PlanToGoal(world, s, goal, spline, &stats);
    log.Add(ok, stats, o);
    if (ok) return true;
    std::vector<Eigen::Vector3d> line{s.position, goal};
    const bool straight_blocked = world.SegmentBlocked(s.position, goal);
    if (straight_blocked) {
      const AStarResult route = astar.Search(world, s.position, goal);
      line = route.found ? ShortcutPath(world, route.path) : std::vector<Eigen::Vector3d>{};
    }
    log.AddFallback(!line.empty());
    if (failed) {
      failed->push_back({{"from", {s.position.x(), s.position.y(), s.position.z()}},
                         {"to", {goal.x(), goal.y(), goal.z()}},
                         {"length", (goal - s.position).norm()},
                         {"straight_blocked", straight_blocked},
                         {"clearance_from", VoxelClearance(world, s.position)},
                         {"clearance_to", VoxelClearance(world, goal)},
                         {"rebounds", stats.rebounds},
                         {"astar_expansions", stats.astar_expansions},
                         {"fallback", !line.empty()}});
      spdlog::debug("fly: optimiser failed on a leg: {}", failed->back().dump());
    }
    if (line.empty()) return false;
    *spline = PolylineSpline(line, o);
    return true;
  };
  // To `goal` at transit speed, facing `face` on the way; false when there is no route.
  nlohmann::json transit_failures = nlohmann::json::array();
  auto go_to = [&](const Eigen::Vector3d& goal, const SiteInstance& face, bool map_it) {
    if ((goal - sim.end()).norm() < 0.05) return true;
    UniformBspline spline;
    if (!plan_leg(transit_planner, transit_options, transit_log, goal, &spline, &transit_failures)) return false;
    const std::size_t from = sim.times().size();
    sim.Fly(spline, [&face](const Eigen::Vector3d& p) { return FacingYaw(face, p); });
    if (map_it) scan_lidar(from, 0.0);
    return true;
  };

  std::vector<CaptureWindow> windows;
  std::vector<std::pair<double, double>> scan_spans;
  nlohmann::json instances_json = nlohmann::json::array();
  Progress progress("fly", scans.size());
  for (const PlannedScan* planned : scans) {
    const SiteInstance& inst = planned->instance;
    nlohmann::json ij = {{"id", inst.id}, {"class", LabelName(inst.label)}, {"D", planned->distance}};
    // Check&Replan against the world model, then the transit to the scan entry (mapped).
    ScanPath path = planned->path;
    const std::size_t planned_waypoints = path.waypoints.size();
    int moved = 0, dropped = 0;
    const bool replan_ok = CheckAndReplan(world, &path, &astar, {}, &moved, &dropped);
    ij["check_and_replan"] = {{"ok", replan_ok}, {"waypoints_planned", planned_waypoints},
                              {"waypoints", path.waypoints.size()}, {"moved", moved}, {"dropped", dropped}};
    if (path.waypoints.empty() || !go_to(path.waypoints.front().position, inst, true)) {
      ij["scanned"] = false;
      spdlog::warn("fly: instance {}: no way to its scan path, skipped", inst.id);
      instances_json.push_back(ij);
      progress.Add();
      continue;
    }
    // Exploration (Alg. 2) on arrival: α of the instance's neighbourhood in the task map; while
    // α < τ, fly the attempt's goals (a new height each attempt), then back to the entry.
    const Eigen::AlignedBox3d region =
        ExplorationRegion(inst, planned->distance, planned->h_min, planned->h_max, options.exploration);
    double alpha = ExplorationRate(task_map, region);
    const double alpha_on_arrival = alpha;
    int attempts = 0, goals_flown = 0, goals_skipped = 0;
    while (options.explore && alpha < options.exploration.tau && attempts < options.max_exploration_attempts) {
      std::vector<Eigen::Vector3d> goals =
          ExplorationGoals(inst, planned->distance, planned->h_min, planned->h_max, attempts, options.exploration);
      ++attempts;
      // Nearest goal first.
      while (!goals.empty() && alpha < options.exploration.tau) {
        auto it = std::min_element(goals.begin(), goals.end(), [&](const auto& a, const auto& b) {
          return (a - sim.end()).squaredNorm() < (b - sim.end()).squaredNorm();
        });
        const Eigen::Vector3d goal = *it;
        goals.erase(it);
        if (world.Blocked(goal) || !go_to(goal, inst, true)) {
          ++goals_skipped;
          continue;
        }
        ++goals_flown;
        alpha = ExplorationRate(task_map, region);
      }
    }
    ij["exploration"] = {{"alpha_on_arrival", alpha_on_arrival}, {"alpha", alpha},
                         {"explored", attempts > 0},         {"attempts", attempts},
                         {"goals_flown", goals_flown},       {"goals_skipped", goals_skipped}};
    if (!go_to(path.waypoints.front().position, inst, true)) {
      ij["scanned"] = false;
      spdlog::warn("fly: instance {}: no way back to its scan path after exploring, skipped", inst.id);
      instances_json.push_back(ij);
      progress.Add();
      continue;
    }
    const double scan_begin = sim.time();
    const std::size_t scan_first_sample = sim.times().size();
    // Columns face the axis all along; walls fly each leg at the yaw of the waypoint it ends at, and a
    // waypoint turned off the normal (a view behind clutter) is held for a frame period.
    auto facing = [&inst](const Eigen::Vector3d& p) { return FacingYaw(inst, p); };
    const double view_hold = 1.0 / capture.fps + 0.1;
    // One Plan&MoveToGoal per leg, stopping at each waypoint: the optimiser has no term that
    // holds a curve on intermediate waypoints, so one spline through a whole sweep shrinks it
    // (its smoothness cost pulls the rows together) and loses coverage.
    UniformBspline spline;
    int legs_failed = 0;
    nlohmann::json failed_legs = nlohmann::json::array();
    for (std::size_t i = 1; i < path.waypoints.size(); ++i) {
      const Eigen::Vector3d& w = path.waypoints[i].position;
      std::function<double(const Eigen::Vector3d&)> yaw = facing;
      double hold = 0.0;
      if (inst.label == Label::kWall) {
        const double want = path.waypoints[i].yaw;
        yaw = [want](const Eigen::Vector3d&) { return want; };
        if (std::abs(WrapAngle(want - FacingYaw(inst, w))) > 1e-2) hold = view_hold;
      }
      if (plan_leg(scan_planner, scan_options, scan_log, w, &spline, &failed_legs))
        sim.Fly(spline, yaw, 0.1, 6.0, hold);
      else
        ++legs_failed;
    }
    const double scan_end = sim.time();
    scan_lidar(scan_first_sample, options.scan_lidar_period);
    windows.push_back({scan_begin, scan_end, inst.id});
    scan_spans.emplace_back(scan_begin, scan_end);
    ij["scanned"] = true;
    ij["scan"] = {{"start", scan_begin},
                  {"end", scan_end},
                  {"legs", path.waypoints.size() - 1},
                  {"legs_failed", legs_failed},
                  {"legs_fallback", static_cast<int>(failed_legs.size()) - legs_failed},
                  {"failed_legs", failed_legs},
                  {"length", path.Length()}};
    instances_json.push_back(ij);
    progress.Add();
  }
  progress.Finish();
  MAVIS_CHECK_INPUT(!windows.empty(), "fly: no instance could be scanned");
  const double flight_seconds = sim.time();

  // Tracking error (evo's APE / RPE on the body at record_rate), whole flight and scans only.
  std::vector<TimedPose> flown_body, reference_body, flown_scan, reference_scan;
  double distance = 0.0;
  for (std::size_t i = 0; i < sim.times().size(); ++i) {
    flown_body.push_back({sim.times()[i], sim.flown()[i]});
    reference_body.push_back({sim.times()[i], sim.reference()[i]});
    if (i > 0) distance += (sim.flown()[i].translation - sim.flown()[i - 1].translation).norm();
    for (const auto& [a, b] : scan_spans)
      if (sim.times()[i] >= a && sim.times()[i] <= b) {
        flown_scan.push_back(flown_body.back());
        reference_scan.push_back(reference_body.back());
      }
  }
  const TrajectoryError error_all = CompareTrajectories(reference_body, flown_body);
  const TrajectoryError error_scan = CompareTrajectories(reference_scan, flown_scan);

  // Contacts of the flown body with the true geometry (entering a contact counts once).
  int collisions = 0;
  nlohmann::json contacts = nlohmann::json::array();  // where each contact began
  double min_clearance = std::numeric_limits<double>::infinity();
  bool in_contact = false;
  const int stride = std::max(1, static_cast<int>(options.record_rate / 20.0));
  for (std::size_t i = 0; i < sim.flown().size(); i += stride) {
    const Eigen::Vector3d& p = sim.flown()[i].translation;
    const double c = lidar.raycaster().Clearance(p, 2.0);
    min_clearance = std::min(min_clearance, c);
    const bool contact = c < options.body_radius;
    if (contact && !in_contact) {
      ++collisions;
      contacts.push_back({{"time", sim.times()[i]}, {"position", {p.x(), p.y(), p.z()}}, {"clearance", c}});
    }
    in_contact = contact;
  }

  // The capture log over the flown trajectory, frames in the scan windows.
  std::vector<Rigid3d> cams;
  for (const Rigid3d& b : sim.flown()) cams.push_back(b * body_from_cam);
  const Trajectory world_from_cam(sim.times(), cams);
  const CaptureSummary summary = RunCapture(site, world_from_cam, windows, capture, out_dir);
  const CaptureLog log = ReadCaptureLog(out_dir);

  // reference.tum: the reference camera at each frame's timestamp (evo_ape tum reference.tum poses_gt.tum).
  const Trajectory reference_traj(sim.times(), sim.reference());
  std::vector<TimedPose> reference_cam, flown_cam;
  for (const CaptureFrame& f : log.frames) {
    reference_cam.push_back({f.timestamp, reference_traj.Sample(f.timestamp) * body_from_cam});
    flown_cam.push_back({f.timestamp, f.world_from_cam_gt.value_or(f.world_from_cam)});
  }
  WriteTum(out_dir / "reference.tum", reference_cam);
  WriteTum(out_dir / "reference_body.tum", reference_body);
  const TrajectoryError error_frames = CompareTrajectories(reference_cam, flown_cam);

  // Coverage per instance from the kept frames at the target GSD.
  int kept = 0;
  std::vector<Rigid3d> kept_poses;
  for (const CaptureFrame& f : log.frames)
    if (!(f.blur_px > options.max_blur_px)) {
      kept_poses.push_back(f.world_from_cam_gt.value_or(f.world_from_cam));
      ++kept;
    }
  double min_coverage = 1.0, min_coverage_observable = 1.0;
  // The samples no kept frame saw: coverage_missed.ply (observable) and coverage_hidden.ply.
  LabelledCloud missed, hidden;
  for (std::size_t k = 0; k < scans.size(); ++k) {
    const SiteInstance* truth = MatchSiteInstance(site.instances, scans[k]->instance);
    if (!truth) continue;
    // A wall is scored on the face the plan scanned: the detected free side, which for a partition
    // wall free on both sides need not be the face the site calls its front.
    SurfaceSamples samples = SampleInstanceSurface(site.mesh, *truth, scans[k]->instance.normal,
                                                   options.coverage_density, 17 + truth->id);
    const std::size_t sampled = samples.points.size();
    DropEmbeddedSamples(site.mesh, lidar.raycaster(), &samples);
    instances_json[k]["coverage_embedded_samples"] = sampled - samples.points.size();
    const std::vector<std::uint8_t> seen = Coverage(
        samples, log.camera, kept_poses, scans[k]->distance * (1.0 + options.gsd_tolerance), lidar.raycaster());
    std::vector<std::uint8_t> observable;
    MarkObservable(samples, seen, world, scans[k]->h_min, scans[k]->h_max,
                   scans[k]->distance * (1.0 + options.gsd_tolerance), log.camera.cy() / log.camera.fy(),
                   lidar.raycaster(), &observable);
    const auto n_seen = std::count(seen.begin(), seen.end(), 1);
    const auto n_observable = std::count(observable.begin(), observable.end(), 1);
    const double cov = seen.empty() ? 0.0 : static_cast<double>(n_seen) / seen.size();
    for (std::size_t i = 0; i < seen.size(); ++i)
      if (!seen[i]) {
        LabelledCloud& cloud = observable[i] ? missed : hidden;
        cloud.points.push_back(samples.points[i].cast<float>());
        cloud.label.push_back(static_cast<std::uint8_t>(truth->label));
        cloud.instance.push_back(truth->id);
      }
    instances_json[k]["observable"] = seen.empty() ? 0.0 : static_cast<double>(n_observable) / seen.size();
    instances_json[k]["coverage_observable"] = n_observable ? static_cast<double>(n_seen) / n_observable : 0.0;
    min_coverage_observable =
        std::min(min_coverage_observable, instances_json[k]["coverage_observable"].get<double>());
    instances_json[k]["coverage"] = cov;
    instances_json[k]["coverage_samples"] = samples.points.size();
    instances_json[k]["frames"] = std::count_if(log.frames.begin(), log.frames.end(),
                                                [&](const CaptureFrame& f) { return f.instance == scans[k]->instance.id; });
    min_coverage = std::min(min_coverage, cov);
  }

  WriteCloud(out_dir / "coverage_missed.ply", missed);
  WriteCloud(out_dir / "coverage_hidden.ply", hidden);

  nlohmann::json j;
  j["version"] = 1;
  j["site"] = site_dir.string();
  j["plan"] = plan_dir.string();
  j["collisions"] = collisions;
  j["contacts"] = contacts;
  j["min_clearance"] = min_clearance;
  j["body_radius"] = options.body_radius;
  j["duration"] = flight_seconds;
  j["distance"] = distance;
  j["max_speed"] = sim.max_speed();
  j["planner"] = {{"transit", transit_log.ToJson()}, {"scan", scan_log.ToJson()}};
  j["planner"]["transit"]["failed_legs"] = transit_failures;
  j["tracker"] = {{"flight", ErrorJson(error_all)}, {"scans", ErrorJson(error_scan)}, {"frames", ErrorJson(error_frames)},
                  {"record_rate", options.record_rate}};
  j["exploration"] = {{"tau", options.exploration.tau}, {"lidar_frames", lidar_frames_used},
                      {"task_map_voxels", task_map.size()}};
  j["capture"] = summary.ToJson();
  j["capture"]["kept_frames"] = kept;
  j["coverage"] = {{"min", min_coverage},
                   {"min_observable", min_coverage_observable},
                   {"gsd_tolerance", options.gsd_tolerance},
                   {"max_blur_px", options.max_blur_px},
                   {"density", options.coverage_density}};
  j["instances"] = instances_json;
  j["wall_seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  WriteFileAtomic(out_dir / "flight.json", j.dump(2) + "\n");
  spdlog::info("fly: {} instances, {:.0f} s flown, {} frames, {} collisions, APE RMSE {:.3f} m, min coverage {:.1f} % -> {}",
               windows.size(), flight_seconds, summary.frames, collisions, error_all.ape_rmse, 100 * min_coverage,
               out_dir.string());
  return j;
}

}  // namespace mavis
