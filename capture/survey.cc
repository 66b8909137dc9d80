#include "capture/survey.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <random>
#include <unordered_map>

#include <spdlog/spdlog.h>

#include "capture/rig.h"
#include "core/error.h"
#include "core/fs.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/voxel.h"
#include "datasets/tum.h"

namespace mavis {
namespace {

// Voxel accumulator: centroid and label votes (instance kept per label).
struct Voxel {
  float x = 0, y = 0, z = 0;
  std::uint32_t n = 0;
  std::array<std::uint16_t, 5> votes{};
  std::array<std::int32_t, 5> instance{-1, -1, -1, -1, -1};
};

// The shared voxel key (core/voxel.h) of a point, its index rounded in float as the survey always did.
std::uint64_t KeyOf(const Eigen::Vector3f& p, float inv) {
  const auto q = [&](float v) { return static_cast<std::int64_t>(std::floor(v * inv)); };
  return VoxelKey(q(p.x()), q(p.y()), q(p.z()));
}

std::vector<TimedPose> ToTimedPoses(const Trajectory& trajectory, double dt) {
  std::vector<TimedPose> out;
  for (double t = trajectory.start_time(); t <= trajectory.end_time() + 1e-9; t += dt) out.push_back({t, trajectory.Sample(t)});
  return out;
}

}  // namespace

void SurveyOptions::Check() const {
  path.Check();
  MAVIS_CHECK_INPUT(speed > 0 && speed <= 10, "survey options: speed must be in (0, 10] m/s, got {}", speed);
  MAVIS_CHECK_INPUT(voxel >= 0.005 && voxel <= 1, "survey options: voxel must be in [0.005, 1] m, got {}", voxel);
  MAVIS_CHECK_INPUT(drift_position >= 0 && drift_yaw_deg >= 0 && jitter_position >= 0,
                    "survey options: drift and jitter must be >= 0");
  MAVIS_CHECK_INPUT(points_per_second > 0 && range_noise >= 0, "survey options: points_per_second > 0 and range_noise >= 0");
}

SurveyResult RunSurvey(const Site& site, const SurveyOptions& options) {
  options.Check();
  LidarOptions lidar_options;
  lidar_options.points_per_second = options.points_per_second;
  lidar_options.range_noise = options.range_noise;
  lidar_options.seed = options.seed;
  const Lidar lidar(site, lidar_options);
  const std::vector<Eigen::Vector3d> waypoints = SurveyWaypoints(site, lidar.raycaster(), options.path);
  WaypointTiming timing;
  timing.speed = options.speed;
  SurveyResult result;
  result.truth = TimeWaypoints(waypoints, timing);
  for (std::size_t i = 1; i < waypoints.size(); ++i) result.path_length += (waypoints[i] - waypoints[i - 1]).norm();
  result.seconds_flown = result.truth.end_time() - result.truth.start_time();
  const Rigid3d body_from_lidar = BodyFromLidar(options.lidar_roll_deg);
  const Trajectory world_from_lidar = result.truth.Transformed(body_from_lidar);
  spdlog::info("survey: {} waypoints, {:.0f} m at {:.1f} m/s = {:.0f} s of flight", waypoints.size(), result.path_length,
               options.speed, result.seconds_flown);

  // Drifting estimate, one drift state per LiDAR frame.
  const double frame_dt = 1.0 / lidar_options.frame_rate;
  const int frames = std::max(1, int(std::floor(result.seconds_flown / frame_dt)));
  std::mt19937_64 rng(options.seed ^ 0x5eedull);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<double> times;
  std::vector<Rigid3d> estimate;
  Eigen::Vector3d drift = Eigen::Vector3d::Zero();
  double yaw = 0.0;
  for (int k = 0; k <= frames; ++k) {
    const double t = result.truth.start_time() + k * frame_dt;
    const Rigid3d truth = result.truth.Sample(t);
    const Eigen::Vector3d jitter(normal(rng), normal(rng), 0.5 * normal(rng));
    Rigid3d e;
    e.rotation = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * truth.rotation;
    e.translation = truth.translation + drift + options.jitter_position * jitter;
    times.push_back(t);
    estimate.push_back(e);
    const double s = std::sqrt(frame_dt);
    drift += options.drift_position * s * Eigen::Vector3d(normal(rng), normal(rng), 0.5 * normal(rng));
    yaw += options.drift_yaw_deg * M_PI / 180 * s * normal(rng);
  }
  result.estimate = Trajectory(times, estimate);
  const Trajectory estimate_lidar = result.estimate.Transformed(body_from_lidar);

  // Expected voxels: the surface area seen through ~2.5 voxel layers of noise (no rehashing
  // of a 10 M voxel map as it grows).
  double area = 0;
  for (const Eigen::Vector3i& f : site.mesh.faces) {
    const Eigen::Vector3f& a = site.mesh.vertices[f[0]];
    area += 0.5 * (site.mesh.vertices[f[1]] - a).cross(site.mesh.vertices[f[2]] - a).norm();
  }
  std::unordered_map<std::uint64_t, Voxel> voxels;
  voxels.reserve(std::size_t(std::clamp(2.5 * area / (options.voxel * options.voxel), 1e5, 4e7)));
  const float inv = float(1.0 / options.voxel);
  // Per frame: points registered in parallel, then fused in voxel-key order, so each voxel is
  // looked up once per frame and neighbouring voxels are visited together (the map is far
  // larger than the caches; random lookups dominated the survey's time).
  struct Keyed {
    std::uint64_t key;
    std::uint32_t index;
  };
  std::vector<Keyed> order;
  std::vector<Eigen::Vector3f> registered;
  Progress progress("survey", frames);
  for (int k = 0; k < frames; ++k) {
    const double t0 = result.truth.start_time() + k * frame_dt;
    const LidarFrame frame = lidar.Scan(world_from_lidar, t0);
    const std::size_t n = frame.size();
    result.points_simulated += n;
    order.resize(n);
    registered.resize(n);
    ParallelFor(n, [&](std::size_t begin, std::size_t end) {
      for (std::size_t i = begin; i < end; ++i) {
        // Registered with the estimate at the point's own time (the estimator de-skews).
        const Rigid3d pose = estimate_lidar.Sample(frame.times[i]);
        registered[i] = (pose * frame.points[i].cast<double>()).cast<float>();
        order[i] = {KeyOf(registered[i], inv), static_cast<std::uint32_t>(i)};
      }
    }, 1024);
    // Ties in point order: the instance of a label is that of its last point, as in time order.
    std::sort(order.begin(), order.end(),
              [](const Keyed& a, const Keyed& b) { return a.key < b.key || (a.key == b.key && a.index < b.index); });
    for (std::size_t first = 0; first < n;) {
      Voxel& v = voxels[order[first].key];
      std::size_t j = first;
      for (; j < n && order[j].key == order[first].key; ++j) {
        const std::size_t i = order[j].index;
        const Eigen::Vector3f& p = registered[i];
        v.x += p.x(), v.y += p.y(), v.z += p.z();
        ++v.n;
        const int label = std::min<int>(frame.labels[i], 4);
        if (v.votes[label] < 65535) ++v.votes[label];
        v.instance[label] = frame.instances[i];
      }
      first = j;
    }
    progress.Add();
  }
  progress.Finish();
  result.map.points.reserve(voxels.size());
  result.map.label.reserve(voxels.size());
  result.map.instance.reserve(voxels.size());
  std::vector<std::pair<std::uint64_t, const Voxel*>> sorted;  // deterministic output order
  sorted.reserve(voxels.size());
  for (const auto& [key, v] : voxels) sorted.emplace_back(key, &v);
  std::sort(sorted.begin(), sorted.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  for (const auto& [key, v] : sorted) {
    const int label = int(std::max_element(v->votes.begin(), v->votes.end()) - v->votes.begin());
    result.map.points.emplace_back(v->x / v->n, v->y / v->n, v->z / v->n);
    result.map.label.push_back(std::uint8_t(label));
    result.map.instance.push_back(v->instance[label]);
  }
  const double t_end = result.truth.end_time();
  result.final_drift = (result.estimate.Sample(t_end).translation - result.truth.Sample(t_end).translation).norm();
  spdlog::info("survey: {} points simulated, map of {} voxels ({} m), final drift {:.3f} m", result.points_simulated,
               result.map.size(), options.voxel, result.final_drift);
  return result;
}

void WriteSurvey(const std::filesystem::path& dir, const SurveyResult& result, const SurveyOptions& options) {
  std::filesystem::create_directories(dir);
  WriteCloud(dir / "map.ply", result.map);
  WriteTum(dir / "trajectory_gt.tum", ToTimedPoses(result.truth, 0.1));
  WriteTum(dir / "trajectory.tum", ToTimedPoses(result.estimate, 0.1));
  nlohmann::json info = {{"magic", "mavis-survey"},
                         {"version", 1},
                         {"options", options},
                         {"points_simulated", result.points_simulated},
                         {"map_points", result.map.size()},
                         {"seconds_flown", result.seconds_flown},
                         {"path_length", result.path_length},
                         {"final_drift", result.final_drift}};
  WriteFileAtomic(dir / "survey.json", info.dump(2) + "\n");
}

}  // namespace mavis
