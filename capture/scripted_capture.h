// Scripted captures: fly a given camera trajectory with perfect tracking and record a capture
// log (motion-blurred frames, true and noisy poses, blur lengths, IMU, LiDAR).
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

#include <nlohmann/json.hpp>

#include "capture/paths.h"
#include "capture/renderer.h"
#include "capture/trajectory.h"
#include "core/camera.h"
#include "datasets/site.h"

namespace mavis {

struct CaptureOptions {
  int width = 640;
  int height = 480;
  double hfov_deg = 70.0;                 // horizontal field of view of the undistorted pinhole
  // OpenCV k1 k2 p1 p2 k3 of a mild wide-angle M12 lens.
  std::vector<double> distortion = {-0.08, 0.015, 0.0004, -0.0003, 0.0};
  double fps = 10.0;
  double exposure = 0.02;                 // s
  int subframes = 8;                      // renders integrated over the exposure (motion blur)
  double pose_noise_m = 0.0;              // RMS position error of poses.tum (3-D), m
  double pose_noise_deg = 0.0;            // RMS rotation error of poses.tum, degrees
  bool lidar = true;                      // write lidar/NNNNNN.ply frames (10 Hz)
  bool imu = true;                        // write imu.csv (200 Hz, BMI088 model)
  bool ground_truth = false;              // write gt/NNNNNN_{depth.exr,instance.png,label.png}
  int msaa = 1;                           // MSAA samples per render pass (anti-aliasing comes from jittered passes)
  double read_noise = 1.0;                // DN
  double full_well = 6000.0;              // electrons
  double vignetting = 0.35;
  bool noise = true;
  std::uint64_t seed = 0;

  void Check() const;
  Camera MakeCamera() const;
  RenderOptions MakeRenderOptions() const;
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(CaptureOptions, width, height, hfov_deg, distortion, fps, exposure,
                                                subframes, pose_noise_m, pose_noise_deg, lidar, imu, ground_truth, msaa,
                                                read_noise, full_well, vignetting, noise, seed)

struct CaptureSummary {
  int frames = 0;
  double seconds = 0.0;       // flight time covered
  double mean_blur_px = 0.0;
  double max_blur_px = 0.0;
  std::size_t lidar_frames = 0;
  std::size_t imu_samples = 0;
  nlohmann::json ToJson() const;
};

// Frame times of an exposure centred on `t`: `n` sub-frame instants (centres of n equal slices).
std::vector<double> SubframeTimes(double t, double exposure, int n);

// Flies `world_from_cam` (camera poses; the body follows through rig.h's forward camera)
// and writes the log at `out` (all at once, on success). `instance` tags the frames.
CaptureSummary RunCapture(const Site& site, const Trajectory& world_from_cam, int instance, const CaptureOptions& options,
                          const std::filesystem::path& out);

// A stretch [start, end] of a flight during which frames are taken, tagged with `instance`.
struct CaptureWindow {
  double start = 0.0, end = 0.0;
  int instance = -1;
};

// RunCapture with frames only inside `windows` (at options.fps from each window's start, ids in
// order); IMU, LiDAR and body_gt.tum cover the whole trajectory. Used by the `fly` mission.
CaptureSummary RunCapture(const Site& site, const Trajectory& world_from_cam, const std::vector<CaptureWindow>& windows,
                          const CaptureOptions& options, const std::filesystem::path& out);

// The scripted orbit of the demo and the pipeline: OrbitPath + RunCapture, frames tagged
// with the instance id.
CaptureSummary CaptureOrbit(const Site& site, const OrbitOptions& orbit, const CaptureOptions& options,
                            const std::filesystem::path& out);

// The same poses re-timed at a constant `speed` (m/s) along the path, turning in place at
// `yaw_rate` (rad/s) where the position does not change.
Trajectory RetimeAtSpeed(const Trajectory& trajectory, double speed, double yaw_rate = 0.8);

}  // namespace mavis
