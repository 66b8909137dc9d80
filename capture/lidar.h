// LiDAR simulator: a Livox Mid-360-like sensor ray-cast against the site with Embree.
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

#include <Eigen/Core>

#include "capture/raycaster.h"
#include "capture/trajectory.h"
#include "datasets/site.h"

namespace mavis {

// Defaults: Livox Mid-360 user manual figures (360° x -7°..52°, 200 000 points/s, 10 Hz,
// 0.1-40 m at 10 % reflectivity, range precision 2 cm at 10 m).
struct LidarOptions {
  double points_per_second = 200000.0;
  double frame_rate = 10.0;           // Hz
  double min_elevation_deg = -7.0;
  double max_elevation_deg = 52.0;
  double min_range = 0.1;             // m
  double max_range = 40.0;            // m
  double range_noise = 0.02;          // σ of the range error, m
  std::uint64_t seed = 0;

  void Check() const;
};

// One frame, points in the sensor frame at each point's own time (no de-skewing, as the real
// sensor delivers them), with the ground truth of the face each ray hit.
struct LidarFrame {
  double start_time = 0.0;
  double end_time = 0.0;
  std::vector<Eigen::Vector3f> points;
  std::vector<double> times;            // absolute, seconds
  std::vector<std::uint8_t> labels;     // Label of the hit face
  std::vector<std::int32_t> instances;  // instance of the hit face, -1 none
  std::vector<std::uint32_t> faces;     // index of the hit face in the site mesh

  std::size_t size() const { return points.size(); }
};

class Lidar {
 public:
  Lidar(const Site& site, const LidarOptions& options = {});

  const LidarOptions& options() const { return options_; }
  const SiteRaycaster& raycaster() const { return raycaster_; }

  // The scan pattern: unit direction (sensor frame, z up) of the sensor's `index`-th point since
  // time 0. A 2-D low-discrepancy (R2) sequence over azimuth and sin(elevation): it never
  // repeats and fills the field of view more densely the longer one integrates, like the Mid-360.
  Eigen::Vector3f Direction(std::uint64_t index) const;

  // The frame of points fired during [start_time, start_time + 1/frame_rate), moving along
  // `world_from_lidar`. Parallel over point batches; deterministic for a seed.
  LidarFrame Scan(const Trajectory& world_from_lidar, double start_time) const;

 private:
  LidarOptions options_;
  std::vector<std::uint8_t> face_label_;
  std::vector<std::int32_t> face_instance_;
  SiteRaycaster raycaster_;
  double sin_min_, sin_max_;
};

// LiDAR frame file of the capture log (lidar/NNNNNN.ply, binary): vertex x y z (float, sensor
// frame), time (double, s), label (uchar), instance (int); comments carry start and end time.
void WriteLidarFrame(const std::filesystem::path& path, const LidarFrame& frame);
LidarFrame ReadLidarFrame(const std::filesystem::path& path);

}  // namespace mavis
