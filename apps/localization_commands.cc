// `mavis localize`: the onboard ESKF (IMU + LiDAR against the prior map) over a capture log;
// `mavis relocalize`: the pose of one scan in the prior map with no initial guess.
#include <iostream>
#include <memory>
#include <tuple>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "apps/command.h"
#include "core/error.h"
#include "core/fs.h"
#include "datasets/point_cloud.h"
#include "flight/localization/localize.h"
#include "flight/localization/relocalize.h"

namespace mavis {
namespace {

struct LocalizeCommandOptions {
  std::string log, map, out;
  std::string init_error;  // "METRES,DEGREES"
  LocalizationOptions localization;

  void Check() {
    if (!init_error.empty()) {
      std::tie(localization.init_error_m, localization.init_error_deg) =
          ParseMetresDegrees(init_error, "localize: --init-error");
    }
    localization.Check();
  }
};

void Setup(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "localize", "ESKF localisation of a capture log (imu.csv, lidar/) in a prior map: DIR/poses_eskf.tum, metrics.json");
  auto o = std::make_shared<LocalizeCommandOptions>();
  LocalizationOptions& l = o->localization;
  cmd->add_option("--log", o->log, "Capture log folder (imu.csv, lidar/, rig.json; body_gt.tum for the start and metrics)")
      ->required();
  cmd->add_option("--map", o->map, "Prior map: map.ply of `mavis survey` (or .pcd), or a site folder (mesh sampled)")
      ->required();
  cmd->add_option("--out", o->out, "Output folder: poses_eskf.tum, body_eskf.tum, metrics.json")->required()->check(OutputDir());
  cmd->add_option("--init-error", o->init_error, "Displace the initial pose: METRES,DEGREES (seeded directions)");
  cmd->add_option("--map-voxel", l.map.voxel, "Map voxel edge for the plane fits, m")->capture_default_str();
  cmd->add_option("--max-residual", l.map.max_residual, "Outlier gate on point-to-plane residuals while uncertain, m")
      ->capture_default_str();
  cmd->add_option("--min-residual", l.map.min_residual, "Outlier gate once converged, m")->capture_default_str();
  cmd->add_option("--scan-voxel", l.scan_voxel, "Scan thinning voxel, m")->capture_default_str();
  cmd->add_option("--max-points", l.max_scan_points, "Points per scan after thinning")->capture_default_str();
  cmd->add_option("--point-sigma", l.eskf.point_sigma, "σ of a point-to-plane residual, m")->capture_default_str();
  cmd->add_option("--max-iterations", l.eskf.max_iterations, "Iterated update: linearisations per scan")
      ->capture_default_str();
  cmd->add_option("--epsilon", l.eskf.epsilon, "Iterated update convergence, ‖(δθ deg, δp cm)‖")->capture_default_str();
  cmd->add_option("--settle", l.settle_seconds, "Seconds left out of the *_settled metrics")->capture_default_str();
  cmd->add_flag("!--no-deskew", l.deskew, "Do not de-skew scans with the IMU motion");
  cmd->add_option("--seed", l.seed, "Random seed (initial-error directions)")
      ->capture_default_str()
      ->check(AtLeast(0));
  cmd->callback([o] {
    o->Check();
    RequireExisting(o->log, "--log");
    RequireExisting(o->map, "--map");
    RunLocalization(o->localization, o->log, o->map, o->out);
    spdlog::info("localize: wrote {}/poses_eskf.tum, body_eskf.tum, metrics.json", o->out);
  });
}

MAVIS_COMMAND(45, Setup);

struct RelocalizeCommandOptions {
  std::string map, scan, out;
  std::string gravity = "0,0,-1";
  double density = 400.0;
  RelocalizerOptions relocalizer;
};

void SetupRelocalize(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "relocalize", "Global relocalisation: the pose of one LiDAR scan (or a short local map) in the prior map, no initial guess");
  auto o = std::make_shared<RelocalizeCommandOptions>();
  RelocalizerOptions& r = o->relocalizer;
  cmd->add_option("--map", o->map, "Prior map: map.ply of `mavis survey` (or .pcd), or a site folder (mesh sampled)")
      ->required();
  cmd->add_option("--scan", o->scan, "Scan (.ply/.pcd, x y z in the sensor frame), e.g. a capture log's lidar/NNNNNN.ply")
      ->required();
  cmd->add_option("--gravity", o->gravity, "Gravity in the scan's frame, GX,GY,GZ (any length; the default is a level sensor)")
      ->capture_default_str();
  cmd->add_option("--out", o->out, "Also write the result JSON to this file")->check(OutputFile());
  cmd->add_option("--map-density", o->density, "Points per m² when --map is a site folder")->capture_default_str()->check(AtLeast(1));
  cmd->add_option("--grid-resolution", r.grid_resolution, "Cell of the finest match grid, m")->capture_default_str();
  cmd->add_option("--max-range", r.max_range, "Scan points used up to this horizontal range, m")->capture_default_str();
  cmd->add_option("--min-fitness", r.min_fitness, "Share of scan points on the map to accept a pose")->capture_default_str();
  cmd->callback([o] {
    RequireExisting(o->map, "--map");
    RequireExisting(o->scan, "--scan");
    o->relocalizer.Check();
    const std::vector<double> g = ParseNumbers(o->gravity, 3, "--gravity");
    const Eigen::Vector3d gravity(g[0], g[1], g[2]);
    MAVIS_CHECK_INPUT(gravity.norm() > 1e-9, "--gravity: {} is zero", o->gravity);
    const std::vector<Eigen::Vector3f> scan = ReadCloud(o->scan).points;
    const Relocalizer relocalizer(ReadPriorMap(o->map, o->density), o->relocalizer);
    const RelocalizationResult res = relocalizer.Relocalize(scan, gravity);
    const Eigen::Vector3d& t = res.map_from_scan.translation;
    const Eigen::Quaterniond& q = res.map_from_scan.rotation;
    const nlohmann::json out = {
        {"accepted", res.accepted}, {"reason", res.reason},
        // world_from_sensor as TUM order (tx ty tz qx qy qz qw): the best rejected pose when not accepted.
        {"map_from_scan", {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()}},
        {"fitness", res.fitness}, {"second_fitness", res.second_fitness}, {"match_score", res.match_score},
        {"second_match_score", res.second_match_score}, {"scan_points", res.scan_points}, {"seconds", res.seconds}};
    if (!o->out.empty()) WriteFileAtomic(o->out, out.dump(1) + "\n");
    std::cout << out.dump(1) << "\n";
    if (!res.accepted) spdlog::warn("relocalize: no pose accepted: {}", res.reason);
  });
}

MAVIS_COMMAND(46, SetupRelocalize);

}  // namespace
}  // namespace mavis
