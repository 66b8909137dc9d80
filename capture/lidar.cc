#include "capture/lidar.h"

#include <cmath>
#include <cstdlib>
#include <random>

#include "core/error.h"
#include "core/parallel.h"
#include "core/ply.h"

namespace mavis {
namespace {

// R2 sequence constants: 1/g and 1/g² for the plastic number g (Roberts' generalised golden ratio).
constexpr double kR2a = 0.7548776662466927;
constexpr double kR2b = 0.5698402909980532;

std::uint64_t Mix(std::uint64_t x) {  // splitmix64 finaliser: decorrelates per-batch seeds
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

}  // namespace

void LidarOptions::Check() const {
  MAVIS_CHECK_INPUT(points_per_second > 0 && frame_rate > 0, "lidar options: points_per_second and frame_rate must be positive");
  MAVIS_CHECK_INPUT(min_elevation_deg >= -90 && max_elevation_deg <= 90 && min_elevation_deg < max_elevation_deg,
                    "lidar options: need -90 <= min_elevation_deg < max_elevation_deg <= 90, got {} and {}",
                    min_elevation_deg, max_elevation_deg);
  MAVIS_CHECK_INPUT(min_range > 0 && max_range > min_range, "lidar options: need 0 < min_range < max_range, got {} and {}",
                    min_range, max_range);
  MAVIS_CHECK_INPUT(range_noise >= 0, "lidar options: range_noise must be >= 0, got {}", range_noise);
}

Lidar::Lidar(const Site& site, const LidarOptions& options)
    : options_(options), face_label_(site.mesh.face_label), face_instance_(site.mesh.face_instance), raycaster_(site.mesh),
      sin_min_(std::sin(options.min_elevation_deg * M_PI / 180)), sin_max_(std::sin(options.max_elevation_deg * M_PI / 180)) {
  options.Check();
  MAVIS_CHECK_INPUT(face_label_.size() == site.mesh.faces.size() && face_instance_.size() == site.mesh.faces.size(),
                    "lidar: the site mesh needs one label and instance per face ({} faces)", site.mesh.faces.size());
}

Eigen::Vector3f Lidar::Direction(std::uint64_t index) const {
  const double n = static_cast<double>(index);
  const double u = 0.5 + kR2a * n, v = 0.5 + kR2b * n;
  const double azimuth = 2 * M_PI * (u - std::floor(u));
  const double s = sin_min_ + (v - std::floor(v)) * (sin_max_ - sin_min_);
  const double c = std::sqrt(std::max(0.0, 1 - s * s));
  return {float(c * std::cos(azimuth)), float(c * std::sin(azimuth)), float(s)};
}

LidarFrame Lidar::Scan(const Trajectory& world_from_lidar, double start_time) const {
  const double rate = options_.points_per_second;
  const auto first = static_cast<std::uint64_t>(std::llround(std::max(0.0, start_time) * rate));
  const auto count = static_cast<std::size_t>(std::llround(rate / options_.frame_rate));
  constexpr std::size_t kBatch = 512;
  const std::size_t num_batches = (count + kBatch - 1) / kBatch;
  struct Batch {
    std::vector<Eigen::Vector3f> points;
    std::vector<double> times;
    std::vector<std::uint32_t> faces;
  };
  std::vector<Batch> batches(num_batches);
  ParallelFor(num_batches, [&](std::size_t b0, std::size_t b1) {
    std::vector<Eigen::Vector3f> origins(kBatch), dirs_world(kBatch), dirs_sensor(kBatch);
    std::vector<double> times(kBatch);
    std::vector<float> distance(kBatch);
    std::vector<std::uint32_t> face(kBatch);
    for (std::size_t b = b0; b < b1; ++b) {
      const std::size_t begin = b * kBatch, m = std::min(kBatch, count - begin);
      for (std::size_t k = 0; k < m; ++k) {
        const std::uint64_t index = first + begin + k;
        times[k] = start_time + static_cast<double>(begin + k) / rate;
        const Rigid3d pose = world_from_lidar.Sample(times[k]);
        dirs_sensor[k] = Direction(index);
        origins[k] = pose.translation.cast<float>();
        dirs_world[k] = (pose.rotation * dirs_sensor[k].cast<double>()).cast<float>();
      }
      raycaster_.Intersect(m, origins.data(), dirs_world.data(), float(options_.min_range),
                           float(options_.max_range + 5 * options_.range_noise), distance.data(), face.data());
      std::mt19937_64 rng(Mix(options_.seed ^ Mix(first + begin)));
      std::normal_distribution<float> noise(0.0f, float(options_.range_noise));
      Batch& out = batches[b];
      for (std::size_t k = 0; k < m; ++k) {
        if (face[k] == kNoHit) continue;
        const float range = distance[k] + (options_.range_noise > 0 ? noise(rng) : 0.0f);
        if (range < options_.min_range || range > options_.max_range) continue;
        out.points.push_back(dirs_sensor[k] * range);
        out.times.push_back(times[k]);
        out.faces.push_back(face[k]);
      }
    }
  });
  LidarFrame frame;
  frame.start_time = start_time;
  frame.end_time = start_time + 1.0 / options_.frame_rate;
  for (auto& b : batches) {
    frame.points.insert(frame.points.end(), b.points.begin(), b.points.end());
    frame.times.insert(frame.times.end(), b.times.begin(), b.times.end());
    frame.faces.insert(frame.faces.end(), b.faces.begin(), b.faces.end());
  }
  frame.labels.resize(frame.faces.size());
  frame.instances.resize(frame.faces.size());
  for (std::size_t i = 0; i < frame.faces.size(); ++i) {
    frame.labels[i] = face_label_[frame.faces[i]];
    frame.instances[i] = face_instance_[frame.faces[i]];
  }
  return frame;
}

void WriteLidarFrame(const std::filesystem::path& path, const LidarFrame& frame) {
  PlyData ply;
  ply.comments = {"mavis lidar frame v1", fmt::format("start_time {:.9f}", frame.start_time),
                  fmt::format("end_time {:.9f}", frame.end_time)};
  PlyElement& v = ply.Add("vertex");
  std::vector<float> x(frame.size()), y(frame.size()), z(frame.size());
  for (std::size_t i = 0; i < frame.size(); ++i) x[i] = frame.points[i].x(), y[i] = frame.points[i].y(), z[i] = frame.points[i].z();
  v.Set("x", x);
  v.Set("y", y);
  v.Set("z", z);
  v.Set("time", frame.times);
  v.Set("label", frame.labels);
  v.Set("instance", frame.instances);
  WritePly(path, ply);
}

LidarFrame ReadLidarFrame(const std::filesystem::path& path) {
  const PlyData ply = ReadPly(path);
  const PlyElement& v = ply.Require("vertex");
  LidarFrame frame;
  const auto x = v.Get<float>("x"), y = v.Get<float>("y"), z = v.Get<float>("z");
  frame.times = v.Get<double>("time");
  frame.labels = v.Get<std::uint8_t>("label");
  frame.instances = v.Get<std::int32_t>("instance");
  frame.points.resize(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) frame.points[i] = {x[i], y[i], z[i]};
  for (const std::string& c : ply.comments) {
    if (c.rfind("start_time ", 0) == 0) frame.start_time = std::strtod(c.c_str() + 11, nullptr);
    if (c.rfind("end_time ", 0) == 0) frame.end_time = std::strtod(c.c_str() + 9, nullptr);
  }
  MAVIS_CHECK_INPUT(frame.start_time <= frame.end_time, "{}: lidar frame start_time after end_time", path.string());
  return frame;
}

}  // namespace mavis
