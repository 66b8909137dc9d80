#include "capture/scripted_capture.h"

#include <algorithm>
#include <cmath>
#include <future>
#include <random>

#include <opencv2/imgcodecs.hpp>
#include <spdlog/spdlog.h>

#include "capture/imu.h"
#include "capture/lidar.h"
#include "capture/rig.h"
#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "core/log.h"
#include "datasets/capture_log.h"
#include "datasets/tum.h"

namespace mavis {

void CaptureOptions::Check() const {
  MAVIS_CHECK_INPUT(width >= 16 && height >= 16 && width <= 8192 && height <= 8192,
                    "capture options: width and height must be in 16..8192, got {}x{}", width, height);
  MAVIS_CHECK_INPUT(hfov_deg > 5 && hfov_deg < 150, "capture options: hfov_deg must be in (5, 150), got {}", hfov_deg);
  MAVIS_CHECK_INPUT(distortion.size() == 5 || distortion.size() == 4,
                    "capture options: distortion needs 4 or 5 coefficients (k1 k2 p1 p2 [k3]), got {}", distortion.size());
  MAVIS_CHECK_INPUT(fps > 0 && fps <= 120, "capture options: fps must be in (0, 120], got {}", fps);
  MAVIS_CHECK_INPUT(exposure > 0 && exposure < 1.0 / fps, "capture options: exposure must be in (0, 1/fps = {} s), got {}",
                    1.0 / fps, exposure);
  MAVIS_CHECK_INPUT(subframes >= 1 && subframes <= 64, "capture options: subframes must be in 1..64, got {}", subframes);
  MAVIS_CHECK_INPUT(pose_noise_m >= 0 && pose_noise_deg >= 0, "capture options: pose noise must be >= 0, got {} m, {} deg",
                    pose_noise_m, pose_noise_deg);
  MakeRenderOptions().Check();
}

Camera CaptureOptions::MakeCamera() const {
  const double f = width / (2.0 * std::tan(hfov_deg * M_PI / 360.0));
  const double k3 = distortion.size() == 5 ? distortion[4] : 0.0;
  Camera camera = Camera::OpenCV(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0, distortion[0],
                                 distortion[1], distortion[2], distortion[3], k3);
  camera.Check("capture camera");
  return camera;
}

RenderOptions CaptureOptions::MakeRenderOptions() const {
  RenderOptions r;
  r.msaa_samples = msaa;
  r.read_noise = read_noise;
  r.full_well = full_well;
  r.vignetting = vignetting;
  r.noise = noise;
  return r;
}

nlohmann::json CaptureSummary::ToJson() const {
  return {{"frames", frames},         {"seconds", seconds},           {"mean_blur_px", mean_blur_px},
          {"max_blur_px", max_blur_px}, {"lidar_frames", lidar_frames}, {"imu_samples", imu_samples}};
}

std::vector<double> SubframeTimes(double t, double exposure, int n) {
  std::vector<double> times(n);
  for (int j = 0; j < n; ++j) times[j] = t - exposure / 2 + exposure * (j + 0.5) / n;
  return times;
}

CaptureSummary RunCapture(const Site& site, const Trajectory& world_from_cam, int instance, const CaptureOptions& options,
                          const std::filesystem::path& out) {
  MAVIS_CHECK_INPUT(world_from_cam.end_time() - world_from_cam.start_time() >= options.exposure,
                    "capture: the trajectory ({:.3f} s) is shorter than one exposure ({} s)",
                    world_from_cam.end_time() - world_from_cam.start_time(), options.exposure);
  return RunCapture(site, world_from_cam, {{world_from_cam.start_time(), world_from_cam.end_time(), instance}}, options,
                    out);
}

CaptureSummary RunCapture(const Site& site, const Trajectory& world_from_cam, const std::vector<CaptureWindow>& windows,
                          const CaptureOptions& options, const std::filesystem::path& out) {
  options.Check();
  const Camera camera = options.MakeCamera();
  Renderer renderer(site, camera, options.MakeRenderOptions());
  spdlog::debug("capture: renderer {}", renderer.Description());
  const Rigid3d body_from_cam = BodyFromForwardCamera();
  const Rigid3d body_from_lidar = BodyFromLidar();
  const Trajectory world_from_body = world_from_cam.Transformed(body_from_cam.Inverse());

  CaptureLogWriter writer(out);
  CaptureSummary summary;
  std::mt19937_64 rng(options.seed ^ 0xca97u);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<std::pair<double, int>> frame_times;  // (mid-exposure time, instance)
  for (const CaptureWindow& w : windows) {
    const double t_begin = std::max(w.start, world_from_cam.start_time()) + options.exposure / 2;
    const double t_end = std::min(w.end, world_from_cam.end_time()) - options.exposure / 2;
    const int n = t_end >= t_begin ? int(std::floor((t_end - t_begin) * options.fps + 1e-9)) + 1 : 0;
    for (int k = 0; k < n; ++k) frame_times.emplace_back(t_begin + k / options.fps, w.instance);
  }
  const int num_frames = static_cast<int>(frame_times.size());
  MAVIS_CHECK_INPUT(num_frames > 0, "capture: no frame fits the {} capture window(s) of the trajectory ({:.3f} s)",
                    windows.size(), world_from_cam.end_time() - world_from_cam.start_time());
  if (options.ground_truth) std::filesystem::create_directories(writer.staging_dir() / "gt");
  Progress progress("capture", num_frames);
  double blur_sum = 0;
  // Image files of the previous frame are encoded and written while this frame renders; the
  // frame is added to the log once its files exist. (Declared after `writer`: it is waited for
  // before the writer goes away, also when an exception unwinds.)
  std::future<void> pending_files;
  CaptureFrame pending_frame;
  auto finish_pending = [&] {
    if (!pending_files.valid()) return;
    pending_files.get();
    writer.AddFrame(pending_frame, cv::Mat());
    progress.Add();
  };
  for (int k = 0; k < num_frames; ++k) {
    const double t = frame_times[k].first;
    std::vector<Rigid3d> subframes;
    for (double ts : SubframeTimes(t, options.exposure, options.subframes)) {
      subframes.push_back(world_from_cam.Sample(ts).Inverse());
    }
    const cv::Mat image = renderer.RenderImage(subframes, options.seed * 1000003 + k);
    const Rigid3d truth = world_from_cam.Sample(t);
    const GroundTruthImages gt = renderer.RenderGroundTruth(truth.Inverse());
    // Blur over the whole shutter interval: poses from its opening to its closing.
    std::vector<Rigid3d> shutter;
    for (int j = 0; j <= options.subframes; ++j) {
      shutter.push_back(world_from_cam.Sample(t - options.exposure / 2 + options.exposure * j / options.subframes).Inverse());
    }
    CaptureFrame frame;
    frame.id = k;
    frame.timestamp = t;
    frame.exposure = options.exposure;
    frame.blur_px = BlurLengthPx(camera, gt.depth, shutter);
    frame.instance = frame_times[k].second;
    frame.world_from_cam_gt = truth;
    // poses.tum: truth with an isotropic error of the requested RMS (per axis σ/√3).
    const Eigen::Vector3d dt(normal(rng), normal(rng), normal(rng));
    const Eigen::Vector3d dr(normal(rng), normal(rng), normal(rng));
    Rigid3d noisy = truth;
    noisy.translation += dt * (options.pose_noise_m / std::sqrt(3.0));
    const Eigen::Vector3d rotvec = dr * (options.pose_noise_deg * M_PI / 180 / std::sqrt(3.0));
    if (rotvec.norm() > 0) noisy.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(rotvec.norm(), rotvec.normalized())) * truth.rotation;
    frame.world_from_cam = noisy;
    frame.image = fmt::format("frames/{:06d}.png", k);
    blur_sum += frame.blur_px;
    summary.max_blur_px = std::max(summary.max_blur_px, frame.blur_px);
    finish_pending();
    pending_frame = frame;
    const std::filesystem::path image_path = FrameImagePath(writer.staging_dir(), frame);
    const std::filesystem::path gt_base = writer.staging_dir() / "gt" / fmt::format("{:06d}", k);
    pending_files = std::async(std::launch::async, [image, gt, image_path, gt_base, write_gt = options.ground_truth] {
      WriteImage(image_path, image);
      if (!write_gt) return;
      WriteImage(gt_base.string() + "_depth.exr", gt.depth);
      cv::Mat instance16;
      gt.instance.convertTo(instance16, CV_16U, 1.0, 1.0);  // id + 1, so 0 means none
      WriteImage(gt_base.string() + "_instance.png", instance16);
      WriteImage(gt_base.string() + "_label.png", gt.label);
    });
  }
  finish_pending();
  progress.Finish();
  summary.frames = num_frames;
  summary.mean_blur_px = blur_sum / num_frames;
  summary.seconds = world_from_cam.end_time() - world_from_cam.start_time();

  CaptureLog meta;
  meta.camera = camera;
  meta.frame_rate = options.fps;
  meta.exposure = options.exposure;
  meta.source = "simulator";
  if (options.imu) {
    ImuOptions imu;
    imu.seed = options.seed;
    meta.imu = SimulateImu(world_from_body, imu);
    summary.imu_samples = meta.imu.size();
  }
  if (options.lidar) {
    LidarOptions lidar_options;
    lidar_options.seed = options.seed;
    const Lidar lidar(site, lidar_options);
    const Trajectory world_from_lidar = world_from_body.Transformed(body_from_lidar);
    std::filesystem::create_directories(writer.staging_dir() / "lidar");
    const double period = 1.0 / lidar_options.frame_rate;
    for (int k = 0; world_from_cam.start_time() + (k + 1) * period <= world_from_cam.end_time() + 1e-9; ++k) {
      const LidarFrame frame = lidar.Scan(world_from_lidar, world_from_cam.start_time() + k * period);
      WriteLidarFrame(writer.staging_dir() / "lidar" / fmt::format("{:06d}.ply", k), frame);
      ++summary.lidar_frames;
    }
  }
  // The rig, so consumers can relate camera, LiDAR and IMU (body) frames.
  nlohmann::json rig = RigToJson({body_from_cam, body_from_lidar});
  rig["imu"] = "BMI088 model at the body origin, 200 Hz";
  rig["options"] = options;
  WriteFileAtomic(writer.staging_dir() / "rig.json", rig.dump(2) + "\n");
  std::vector<TimedPose> body;
  for (double t = world_from_body.start_time(); t <= world_from_body.end_time() + 1e-9; t += 0.02) {
    body.push_back({t, world_from_body.Sample(t)});
  }
  WriteTum(writer.staging_dir() / "body_gt.tum", body);
  writer.Finish(meta);
  spdlog::info("capture: {} frames, blur mean {:.2f} px max {:.2f} px, {} lidar frames, {} imu samples -> {}",
               summary.frames, summary.mean_blur_px, summary.max_blur_px, summary.lidar_frames, summary.imu_samples,
               out.string());
  return summary;
}

CaptureSummary CaptureOrbit(const Site& site, const OrbitOptions& orbit, const CaptureOptions& options,
                            const std::filesystem::path& out) {
  options.Check();
  const SiteRaycaster raycaster(site.mesh);
  const Trajectory path = OrbitPath(site, raycaster, options.MakeCamera(), orbit);
  return RunCapture(site, path, orbit.instance, options, out);
}

Trajectory RetimeAtSpeed(const Trajectory& trajectory, double speed, double yaw_rate) {
  MAVIS_CHECK_INPUT(speed > 0 && yaw_rate > 0, "retime: speed and yaw_rate must be positive, got {} and {}", speed, yaw_rate);
  const auto& poses = trajectory.poses();
  std::vector<double> times = {0.0};
  for (std::size_t i = 1; i < poses.size(); ++i) {
    const double move = (poses[i].translation - poses[i - 1].translation).norm() / speed;
    const double turn = poses[i].rotation.angularDistance(poses[i - 1].rotation) / yaw_rate;
    times.push_back(times.back() + std::max({move, turn, 1e-3}));
  }
  return Trajectory(std::move(times), poses);
}

}  // namespace mavis
