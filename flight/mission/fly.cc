#include "flight/mission/fly.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <random>

#include <spdlog/spdlog.h>

#include "capture/lidar.h"
#include "capture/rig.h"
#include "core/error.h"
#include "core/fs.h"
#include "datasets/capture_log.h"
#include "datasets/point_cloud.h"
#include "datasets/site.h"
#include "datasets/tum.h"
#include "flight/control/flight_sim.h"
#include "flight/mission/mission.h"
#include "flight/mission/plan_stage.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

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

// Flying on the estimate, the log holds what the vehicle believed: poses.tum (RunCapture wrote the
// truth there) becomes the estimated world_from_cam at the frame times and covariance.csv the
// estimator's covariance of (δθ body, δp world) after the last LiDAR update before each frame
// (P₀ before the first). Returns flight.json's "estimator" figures:
// evo's APE of the estimate against the truth over the flight (body, record_rate) and on the frames.
nlohmann::json WriteEstimate(const Vehicle& sim, const LocalizationOptions& options, const Rigid3d& body_from_cam,
                             const fs::path& out_dir) {
  std::vector<TimedPose> flown, believed;
  for (std::size_t i = 0; i < sim.times().size(); ++i) {
    flown.push_back({sim.times()[i], sim.flown()[i]});
    believed.push_back({sim.times()[i], sim.estimated()[i]});
  }
  std::vector<Rigid3d> believed_cams;
  for (const Rigid3d& b : sim.estimated()) believed_cams.push_back(b * body_from_cam);
  const Trajectory believed_cam(sim.times(), believed_cams);
  const std::vector<TimedPose> truth_cams = ReadTum(out_dir / "poses_gt.tum");
  std::vector<TimedPose> estimate;
  std::string csv = "timestamp";
  const char* names[6] = {"th_x", "th_y", "th_z", "p_x", "p_y", "p_z"};
  for (int r = 0; r < 6; ++r)
    for (int c = r; c < 6; ++c) csv += fmt::format(",{}_{}", names[r], names[c]);
  csv += "\n";
  for (const TimedPose& gt : truth_cams) {
    estimate.push_back({gt.timestamp, believed_cam.Sample(gt.timestamp)});
    // The covariance after the last LiDAR update before the frame (at most a frame period old).
    const std::vector<double>& at = sim.covariance_times();
    const auto it = std::upper_bound(at.begin(), at.end(), gt.timestamp);
    const Matrix6d p = it == at.begin() ? Matrix6d(InitialCovariance(options).topLeftCorner<6, 6>())
                                        : sim.covariance()[it - at.begin() - 1];
    csv += fmt::format("{:.6f}", gt.timestamp);
    for (int r = 0; r < 6; ++r)
      for (int c = r; c < 6; ++c) csv += fmt::format(",{:.6e}", p(r, c));
    csv += "\n";
  }
  WriteTum(out_dir / "poses.tum", estimate);
  WriteFileAtomic(out_dir / "covariance.csv", csv);
  int updated = 0;
  double correspondences = 0, iterations = 0;
  for (const ScanUpdateStats& u : sim.updates()) {
    if (u.eskf.iterations == 0) continue;
    ++updated;
    correspondences += u.eskf.correspondences;
    iterations += u.eskf.iterations;
  }
  nlohmann::json j = {{"body", TrajectoryMetrics(flown, believed)},
                      {"scans", sim.updates().size()},
                      {"updated", updated},
                      {"mean_correspondences", updated ? correspondences / updated : 0.0},
                      {"mean_iterations", updated ? iterations / updated : 0.0},
                      {"final_position_sigma", sim.estimator()->PositionSigma()},
                      {"final_attitude_sigma_deg", sim.estimator()->AttitudeSigmaDeg()}};
  if (!truth_cams.empty()) j["frames"] = TrajectoryMetrics(truth_cams, estimate);
  return j;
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
  MAVIS_CHECK_INPUT(estimator == "truth" || estimator == "eskf", "fly: estimator must be 'truth' or 'eskf', got '{}'",
                    estimator);
  MAVIS_CHECK_INPUT(fault_action == "hold" || fault_action == "land", "fly: fault_action must be 'hold' or 'land', got '{}'",
                    fault_action);
  MAVIS_CHECK_INPUT(fault_hold_seconds >= 0 && land_speed > 0,
                    "fly: fault_hold_seconds must be >= 0 and land_speed > 0, got {} and {}", fault_hold_seconds, land_speed);
  MAVIS_CHECK_INPUT(lidar_dropout_seconds >= 0, "fly: lidar_dropout_seconds must be >= 0, got {}", lidar_dropout_seconds);
  MAVIS_CHECK_INPUT(imu.rate > 0 && imu.rate <= quadrotor.rate && std::abs(std::remainder(quadrotor.rate / imu.rate, 1.0)) < 1e-9,
                    "fly: imu.rate must divide the quadrotor rate {} Hz, got {}", quadrotor.rate, imu.rate);
  localization.Check();
  imu.Check();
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
  options.imu.seed = given.capture.seed + 2;
  // The simulator's gravity for the IMU it simulates and the filter that integrates it.
  options.imu.gravity = options.quadrotor.gravity;
  options.localization.eskf.gravity = options.quadrotor.gravity;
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
  LidarOptions lidar_options;
  lidar_options.seed = capture.seed;
  const Lidar lidar(site, lidar_options);
  const Rigid3d body_from_cam = BodyFromForwardCamera();

  std::unique_ptr<PlaneMap> planes;  // the estimator's view of the prior map
  if (options.estimator == "eskf") planes = std::make_unique<PlaneMap>(prior.points, options.localization.map);

  Mission mission(options, scans, lidar, PriorWorldModel(prior_points, 0.1, options.inflation), capture.fps,
                  planes.get());
  mission.Run();
  const Vehicle& sim = mission.vehicle();
  const VoxelMap& world = mission.world();
  const std::vector<CaptureWindow>& windows = mission.windows();
  nlohmann::json& instances_json = mission.instances();
  MAVIS_CHECK_INPUT(!windows.empty(), "fly: no instance could be scanned{}",
                    mission.fault().is_null() ? "" : " (estimator fault: " + mission.fault()["reason"].get<std::string>() + ")");
  const double flight_seconds = sim.time();

  // Tracking error (evo's APE / RPE on the body at record_rate), whole flight and scans only.
  std::vector<TimedPose> flown_body, reference_body, flown_scan, reference_scan;
  double distance = 0.0;
  for (std::size_t i = 0; i < sim.times().size(); ++i) {
    flown_body.push_back({sim.times()[i], sim.flown()[i]});
    reference_body.push_back({sim.times()[i], sim.reference()[i]});
    if (i > 0) distance += (sim.flown()[i].translation - sim.flown()[i - 1].translation).norm();
    for (const auto& [a, b] : mission.scan_spans())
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
  nlohmann::json estimator_json = {{"kind", options.estimator}};
  if (options.estimator == "eskf") estimator_json.update(WriteEstimate(sim, options.localization, body_from_cam, out_dir));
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
  for (std::size_t k = 0; k < instances_json.size(); ++k) {  // a fault ends the mission early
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
  j["planner"] = mission.PlannerJson();
  j["tracker"] = {{"flight", ErrorJson(error_all)}, {"scans", ErrorJson(error_scan)}, {"frames", ErrorJson(error_frames)},
                  {"record_rate", options.record_rate}};
  j["estimator"] = estimator_json;
  j["fault"] = mission.fault();
  j["exploration"] = {{"tau", options.exploration.tau}, {"lidar_frames", mission.lidar_frames_used()},
                      {"task_map_voxels", mission.task_map().size()}};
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
