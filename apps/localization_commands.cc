// `mavis localize`: the onboard ESKF (IMU + LiDAR against the prior map) over a capture log.
#include <memory>
#include <tuple>

#include <spdlog/spdlog.h>

#include "apps/command.h"
#include "core/error.h"
#include "flight/localization/localize.h"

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

}  // namespace
}  // namespace mavis
