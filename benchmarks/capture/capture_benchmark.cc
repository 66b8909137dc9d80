// End-to-end sensor speed on the `paper` site: LiDAR simulation against real time on one core,
// motion-blurred 640x480 camera frames per second on two cores, and (with --survey) the whole
// mapping survey. Writes benchmarks/results/capture.json with the machine it ran on.
#include <chrono>
#include <ctime>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <unistd.h>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "capture/lidar.h"
#include "capture/renderer.h"
#include "capture/scripted_capture.h"
#include "capture/survey.h"
#include "core/fs.h"
#include "core/parallel.h"
#include "datasets/site_generator.h"
#include "benchmarks/machine.h"

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }
// CPU time of the whole process (all threads, llvmpipe's included): on a shared machine the
// figure per CPU-second is what one idle core would deliver.
double CpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}


}  // namespace

int main(int argc, char** argv) {
  using namespace mavis;
  bool survey = false;
  bool lidar_only = false, camera_only = false;
  mavis::CaptureOptions capture;
  int max_lamps = -1;
  bool profile = false;
  std::string preset = "paper";
  std::string out = std::string(MAVIS_SOURCE_DIR) + "/benchmarks/results/capture.json";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--survey") survey = true;
    else if (a == "--preset" && i + 1 < argc) preset = argv[++i];
    else if (a == "--out" && i + 1 < argc) out = argv[++i];
    else if (a == "--msaa" && i + 1 < argc) capture.msaa = std::atoi(argv[++i]);
    else if (a == "--camera-only") camera_only = true;
    else if (a == "--lamps" && i + 1 < argc) max_lamps = std::atoi(argv[++i]);
    else if (a == "--lidar-only") lidar_only = true;
    else if (a == "--profile") profile = true;  // stage times (drains the GL pipeline per stage)
  }
  // llvmpipe's rasteriser threads: the camera figure is for two cores.
  setenv("LP_NUM_THREADS", "2", 0);
  nlohmann::json result = {{"machine", {{"cpu", CpuModel()},
                                        {"cores", Shell("nproc")},
                                        {"load_average_at_start", LoadAverage()}}},
                           {"preset", preset}};
  SiteOptions site_options;
  site_options.preset = preset;
  auto t0 = Clock::now();
  const Site site = GenerateSite(site_options);
  result["site_seconds"] = Seconds(t0);
  result["site_faces"] = site.mesh.faces.size();

  // LiDAR on one thread: a drone crossing the hall at 1.5 m/s, 50 frames (5 s of sensor time).
  if (!camera_only) {
    SetNumThreads(1);
    const Lidar lidar(site);
    const Eigen::Vector3d mid = 0.5 * (site.bounds_min + site.bounds_max);
    const Trajectory path({0.0, 10.0}, {Rigid3d(Eigen::Quaterniond::Identity(), mid - Eigen::Vector3d(7.5, 0, 0)),
                                        Rigid3d(Eigen::Quaterniond::Identity(), mid + Eigen::Vector3d(7.5, 0, 0))});
    constexpr int kFrames = 50;
    std::size_t points = 0;
    t0 = Clock::now();
    const double cpu0 = CpuSeconds();
    for (int k = 0; k < kFrames; ++k) points += lidar.Scan(path, k * 0.1).size();
    const double seconds = Seconds(t0), cpu = CpuSeconds() - cpu0;
    const double rays = kFrames * lidar.options().points_per_second / lidar.options().frame_rate;
    result["lidar"] = {{"threads", 1},
                       {"frames", kFrames},
                       {"rays", rays},
                       {"returns", points},
                       {"seconds", seconds},
                       {"rays_per_second", rays / seconds},
                       {"times_real_time", (kFrames * 0.1) / seconds},
                       {"cpu_seconds", cpu},
                       {"rays_per_cpu_second", rays / cpu},
                       {"times_real_time_per_cpu_second", (kFrames * 0.1) / cpu}};
    std::printf("lidar: %.2f M rays/s on 1 thread = %.1fx real time (%.2f M rays per CPU-second)\n", rays / seconds / 1e6,
                kFrames * 0.1 / seconds, rays / cpu / 1e6);
  }

  // Camera: 640x480, 8 sub-frames per exposure, llvmpipe on 2 threads.
  if (!lidar_only) {
    SetNumThreads(2);
    RenderOptions render = capture.MakeRenderOptions();
    if (max_lamps >= 0) render.max_lamps = max_lamps;
    render.profile = profile;
    Renderer renderer(site, capture.MakeCamera(), render);
    const Eigen::Vector3d mid = 0.5 * (site.bounds_min + site.bounds_max);
    auto pose_at = [&](double t) {
      Eigen::Matrix3d r;  // looking along +x, level
      r << 0, 0, 1, -1, 0, 0, 0, -1, 0;
      return Rigid3d(Eigen::Quaterniond(r), mid + Eigen::Vector3d(0, 1.5 * t, -1.5)).Inverse();
    };
    constexpr int kFrames = 10;
    renderer.RenderImage({pose_at(0)}, 0);  // warm-up (shader JIT)
    const auto warm_up_stages = renderer.StageSeconds();
    t0 = Clock::now();
    const double cpu0 = CpuSeconds();
    for (int k = 0; k < kFrames; ++k) {
      std::vector<Rigid3d> subframes;
      for (double ts : SubframeTimes(0.1 * k, capture.exposure, capture.subframes)) subframes.push_back(pose_at(ts));
      renderer.RenderImage(subframes, k);
    }
    const double seconds = Seconds(t0), cpu = CpuSeconds() - cpu0;
    t0 = Clock::now();
    for (int k = 0; k < kFrames; ++k) renderer.RenderGroundTruth(pose_at(0.1 * k));
    const double truth_seconds = Seconds(t0);
    result["camera"] = {{"width", capture.width},
                        {"height", capture.height},
                        {"subframes", capture.subframes},
                        {"msaa", capture.msaa},
                        {"render_size", {renderer.RenderCamera().width, renderer.RenderCamera().height}},
                        {"gl", renderer.Description()},
                        {"frames", kFrames},
                        {"seconds", seconds},
                        {"frames_per_second", kFrames / seconds},
                        {"cpu_seconds", cpu},
                        {"frames_per_two_cpu_seconds", 2 * kFrames / cpu},
                        {"cpu_seconds_per_frame", cpu / kFrames},
                        {"ground_truth_per_second", kFrames / truth_seconds}};
    if (profile) result["camera"]["stage_seconds_per_frame"] = [&] {
      nlohmann::json stages;
      for (const auto& [stage, s] : renderer.StageSeconds()) {
        const auto w = warm_up_stages.find(stage);
        stages[stage] = (s - (w == warm_up_stages.end() ? 0.0 : w->second)) / kFrames;
      }
      return stages;
    }();
    std::printf("camera: %.2f blurred frames/s (%d sub-frames; %.2f per 2 CPU-seconds), ground truth %.1f/s\n",
                kFrames / seconds, capture.subframes, 2 * kFrames / cpu, kFrames / truth_seconds);

    // A whole scripted capture (render, ground-truth pass for the blur length, PNG files, the
    // log), camera only: 2 s of flight at 10 frames/s along the same line.
    const fs::path log_dir = fs::temp_directory_path() / fmt::format("mavis_capture_benchmark_{}", ::getpid());
    CaptureOptions log_options = capture;
    log_options.lidar = false;
    log_options.imu = false;
    std::vector<double> times;
    std::vector<Rigid3d> world_from_cam;
    for (int k = 0; k <= 25; ++k) times.push_back(0.1 * k), world_from_cam.push_back(pose_at(0.1 * k).Inverse());
    t0 = Clock::now();
    const double log_cpu0 = CpuSeconds();
    const CaptureSummary summary = RunCapture(site, Trajectory(times, world_from_cam), -1, log_options, log_dir);
    const double log_seconds = Seconds(t0), log_cpu = CpuSeconds() - log_cpu0;
    fs::remove_all(log_dir);
    result["capture_log"] = {{"frames", summary.frames},
                             {"seconds", log_seconds},
                             {"frames_per_second", summary.frames / log_seconds},
                             {"cpu_seconds_per_frame", log_cpu / summary.frames},
                             {"frames_per_two_cpu_seconds", 2 * summary.frames / log_cpu},
                             {"includes", "renderer set-up, blurred frame, ground-truth pass, blur length, PNG, log"}};
    std::printf("capture log: %d frames in %.1f s = %.2f frames/s (%.2f per 2 CPU-seconds)\n", summary.frames,
                log_seconds, summary.frames / log_seconds, 2 * summary.frames / log_cpu);
  }

  if (survey) {
    SetNumThreads(0);
    t0 = Clock::now();
    const double cpu0 = CpuSeconds();
    const SurveyResult r = RunSurvey(site, SurveyOptions{});
    const double seconds = Seconds(t0);
    result["survey"] = {{"seconds", seconds},
                        {"cpu_seconds", CpuSeconds() - cpu0},
                        {"seconds_flown", r.seconds_flown},
                        {"path_length", r.path_length},
                        {"points_simulated", r.points_simulated},
                        {"map_points", r.map.size()},
                        {"final_drift", r.final_drift}};
    std::printf("survey: %.0f s for %.0f s of flight, %zu map points\n", seconds, r.seconds_flown, r.map.size());
  }
  result["load_average_at_end"] = LoadAverage();
  std::filesystem::create_directories(std::filesystem::path(out).parent_path());
  WriteFileAtomic(out, result.dump(2) + "\n");
  std::printf("wrote %s\n", out.c_str());
  return 0;
}
