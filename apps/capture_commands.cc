// `mavis survey` (the LiDAR mapping flight) and `mavis capture` (scripted capture logs).
#include <filesystem>
#include <memory>
#include <tuple>

#include <spdlog/spdlog.h>

#include "apps/command.h"
#include "capture/scripted_capture.h"
#include "capture/survey.h"
#include "core/error.h"
#include "datasets/site.h"
#include "datasets/tum.h"

namespace mavis {
namespace {

struct SurveyCommandOptions {
  std::string site;
  std::string out;
  SurveyOptions survey;

  void Check() const {
    MAVIS_CHECK_INPUT(!site.empty(), "survey: --site is required");
    MAVIS_CHECK_INPUT(!out.empty(), "survey: --out is required");
    survey.Check();
  }
};

struct CaptureCommandOptions {
  std::string site;
  std::string path;        // TUM file of world_from_cam poses
  int orbit = -1;          // instance id to orbit
  std::string out;
  std::string pose_noise;  // "METRES,DEGREES"
  double speed = 0.0;      // m/s; 0 keeps the path's own timing (the orbit uses 0.5)
  OrbitOptions orbit_options;
  CaptureOptions capture;

  void Check() {
    MAVIS_CHECK_INPUT(!site.empty() && !out.empty(), "capture: --site and --out are required");
    MAVIS_CHECK_INPUT(path.empty() != (orbit < 0), "capture: give exactly one of --path FILE.tum and --orbit INSTANCE");
    MAVIS_CHECK_INPUT(speed >= 0, "capture: --speed must be >= 0, got {}", speed);
    if (!pose_noise.empty()) {
      std::tie(capture.pose_noise_m, capture.pose_noise_deg) = ParseMetresDegrees(pose_noise, "capture: --pose-noise");
    }
    orbit_options.instance = orbit;
    if (speed > 0) orbit_options.speed = speed;
    capture.Check();
    orbit_options.Check();
  }
};

void Setup(CLI::App& app) {
  {
    auto* cmd = app.add_subcommand("survey", "Mapping flight over a site: LiDAR prior map DIR/map.ply");
    auto o = std::make_shared<SurveyCommandOptions>();
    cmd->add_option("--site", o->site, "Site folder (mavis site generate)")->required();
    cmd->add_option("--out", o->out, "Output folder: map.ply, trajectory*.tum, survey.json")->required()->check(OutputDir());
    cmd->add_option("--speed", o->survey.speed, "Cruise speed, m/s")->capture_default_str();
    cmd->add_option("--height", o->survey.path.height, "Flight height, m (0: mid-height)")->capture_default_str();
    cmd->add_option("--leg-spacing", o->survey.path.leg_spacing, "Lawn-mower leg spacing, m")->capture_default_str();
    cmd->add_option("--margin", o->survey.path.margin, "Clearance to every surface, m")->capture_default_str();
    cmd->add_option("--voxel", o->survey.voxel, "Map voxel size, m")->capture_default_str();
    cmd->add_option("--lidar-roll", o->survey.lidar_roll_deg, "LiDAR mount roll, degrees")->capture_default_str();
    cmd->add_option("--drift", o->survey.drift_position, "Odometry position drift, m/sqrt(s)")->capture_default_str();
    cmd->add_option("--seed", o->survey.seed, "Random seed")->capture_default_str()->check(AtLeast(0));
    cmd->callback([o] {
      o->Check();
      const Site site = ReadSite(o->site);
      const SurveyResult result = RunSurvey(site, o->survey);
      WriteSurvey(o->out, result, o->survey);
      spdlog::info("survey: wrote {}", (std::filesystem::path(o->out) / "map.ply").string());
    });
  }
  {
    auto* cmd = app.add_subcommand("capture", "Scripted capture log along a TUM path or an orbit of one instance");
    auto o = std::make_shared<CaptureCommandOptions>();
    cmd->add_option("--site", o->site, "Site folder")->required();
    cmd->add_option("--path", o->path, "TUM trajectory of the camera (world_from_cam)");
    cmd->add_option("--orbit", o->orbit, "Instance id to circle (site.json)");
    cmd->add_option("--out", o->out, "Capture log folder")->required()->check(OutputDir());
    cmd->add_option("--pose-noise", o->pose_noise, "Error of poses.tum: RMS METRES,DEGREES");
    cmd->add_option("--width", o->capture.width, "Image width")->capture_default_str();
    cmd->add_option("--height", o->capture.height, "Image height")->capture_default_str();
    cmd->add_option("--hfov", o->capture.hfov_deg, "Horizontal field of view, degrees")->capture_default_str();
    cmd->add_option("--fps", o->capture.fps, "Frame rate, Hz")->capture_default_str();
    cmd->add_option("--exposure", o->capture.exposure, "Exposure time, s")->capture_default_str();
    cmd->add_option("--subframes", o->capture.subframes, "Renders per exposure (motion blur)")->capture_default_str();
    cmd->add_option("--speed", o->speed, "Flight speed, m/s (orbit default 0.5; re-times a --path)");
    cmd->add_option("--distance", o->orbit_options.distance, "Orbit: distance to the surface, m (0: from the FOV)")
        ->capture_default_str();
    cmd->add_option("--height-min", o->orbit_options.height_min, "Orbit: lowest height, m (0: automatic)");
    cmd->add_option("--height-max", o->orbit_options.height_max, "Orbit: highest height, m (0: automatic)");
    cmd->add_option("--min-arc", o->orbit_options.min_arc_deg,
                    "Orbit: narrowest free arc to sweep when the circle is blocked, degrees")
        ->capture_default_str();
    cmd->add_option("--seed", o->capture.seed, "Random seed")->capture_default_str()->check(AtLeast(0));
    cmd->add_flag("!--no-lidar", o->capture.lidar, "Do not write LiDAR frames");
    cmd->add_flag("!--no-imu", o->capture.imu, "Do not write imu.csv");
    cmd->add_flag("--ground-truth", o->capture.ground_truth, "Also write depth, instance and label images (gt/)");
    cmd->callback([o] {
      o->Check();
      const Site site = ReadSite(o->site);
      CaptureSummary summary;
      if (o->orbit >= 0) {
        summary = CaptureOrbit(site, o->orbit_options, o->capture, o->out);
      } else {
        RequireExisting(o->path, "--path");
        std::vector<double> times;
        std::vector<Rigid3d> poses;
        for (const TimedPose& p : ReadTum(o->path)) times.push_back(p.timestamp), poses.push_back(p.pose);
        MAVIS_CHECK_INPUT(poses.size() >= 2, "--path {}: need at least 2 poses, got {}", o->path, poses.size());
        Trajectory path(std::move(times), std::move(poses));
        if (o->speed > 0) path = RetimeAtSpeed(path, o->speed);
        summary = RunCapture(site, path, -1, o->capture, o->out);
      }
      spdlog::info("capture: {}", summary.ToJson().dump());
    });
  }
}

MAVIS_COMMAND(20, Setup);

}  // namespace
}  // namespace mavis
