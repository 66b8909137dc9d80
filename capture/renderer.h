// Camera simulator: renders a Site with OpenGL in a headless EGL context (Mesa llvmpipe here,
// the vendor EGL on a GPU machine), then applies the lens, motion blur, vignetting and noise.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/camera.h"
#include "core/rigid3.h"
#include "datasets/site.h"

namespace mavis {

// No usable EGL/OpenGL context (message carries the EGL error); tests skip on it.
class RenderContextError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct RenderOptions {
  // Anti-aliasing is by accumulation: every pass is rendered with its own sub-pixel offset and the
  // passes are averaged, so the motion-blur sub-frames anti-alias the frame at no extra cost.
  int aa_passes = 4;             // at least this many jittered passes per frame (poses repeated when fewer)
  int msaa_samples = 1;          // extra MSAA samples per pass (clamped to what GL supports)
  double render_scale = 1.0;     // undistorted render pixels per output pixel at the centre
  double near = 0.05;            // clip planes, m
  double far = 200.0;
  double ambient = 0.18;         // share of the albedo lit without any lamp
  double lamp_power = 14.0;      // lamp intensity: irradiance lamp_power / d² at d metres
  double lamp_spacing = 8.0;     // lamps on a grid under the roof, m
  int max_lamps = 8;             // nearest lamps shaded per frame (the rest fall under `ambient`)
  double vignetting = 0.35;      // relative darkening in the image corners (cos⁴-like falloff)
  double gain = 1.0;             // linear radiance → [0, 1] signal
  double full_well = 6000.0;     // electrons at white: shot noise σ² = signal · 255² / full_well (DN²)
  double read_noise = 1.5;       // Gaussian read noise σ, 8-bit DN
  bool noise = true;             // shot and read noise on the 8-bit image
  bool profile = false;          // time the stages (waits for the GL pipeline, see StageSeconds())

  void Check() const;
};

// Ground truth at the output camera: z-depth (CV_32F, metres, 0 where nothing), instance id
// (CV_32S, -1 none) and label (CV_8U).
struct GroundTruthImages {
  cv::Mat depth;
  cv::Mat instance;
  cv::Mat label;
};

class Renderer {
 public:
  // Uploads the site once. Throws RenderContextError when no EGL context can be made.
  Renderer(const Site& site, const Camera& camera, const RenderOptions& options = {});
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  const Camera& camera() const;

  // An 8-bit BGR frame integrating the exposure: one sub-pixel-jittered render per
  // `cam_from_world` sub-frame pose (sampled evenly over the shutter time; poses repeated up to
  // aa_passes), averaged, then lens, vignetting and noise seeded by `seed`.
  cv::Mat RenderImage(const std::vector<Rigid3d>& cam_from_world_subframes, std::uint64_t seed);
  // Linear radiance of one instant (CV_32FC3, before the lens/noise stage), in the undistorted
  // render camera (see RenderCamera()).
  cv::Mat RenderRadiance(const Rigid3d& cam_from_world);
  GroundTruthImages RenderGroundTruth(const Rigid3d& cam_from_world);

  // The undistorted pinhole camera the GL pass renders with (covers the whole output FOV).
  const Camera& RenderCamera() const;
  // OpenGL vendor/renderer strings, for logs and benchmark records.
  std::string Description() const;
  // Seconds spent per stage of RenderImage / RenderGroundTruth so far (draw, readback, lens_sensor,
  // ground_truth); filled when RenderOptions::profile is set.
  std::map<std::string, double> StageSeconds() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Lamp positions the renderer uses for `site` (a grid under the roof), world frame.
std::vector<Eigen::Vector3d> SiteLamps(const Site& site, double spacing);

// True motion blur length in pixels: the largest image-space path length over the exposure of the
// scene points seen at the middle sub-frame (back-projected from `depth`, sampled every `stride`
// pixels) through the sub-frame poses.
double BlurLengthPx(const Camera& camera, const cv::Mat& depth, const std::vector<Rigid3d>& cam_from_world_subframes,
                    int stride = 8);

}  // namespace mavis
