// mavis refine: pose refinement of a capture log (features, matching, bundle adjustment).
#include <filesystem>
#include <iostream>

#include "apps/command.h"
#include "recon/refine.h"

namespace mavis {
namespace {

struct RefineArgs {
  std::string log, out, keep, instances;
  RefineOptions options;
  std::string site, map;
};

void Setup(CLI::App& app) {
  auto* cmd = app.add_subcommand("refine", "Refine the poses of a capture log (SIFT, guided matching, Ceres BA)");
  auto args = std::make_shared<RefineArgs>();
  RefineOptions& o = args->options;
  cmd->add_option("--log", args->log, "Capture log folder")->required();
  cmd->add_option("--out", args->out, "Output folder (poses.tum, sparse/, points.ply, metrics.json, views/)")
      ->required()
      ->check(OutputDir());
  cmd->add_option("--keep", args->keep, "Triage keep-list (keep.txt: kept frame ids, one per line)");
  cmd->add_option("--instances", args->instances, "instances.json for per-instance view sets and points");
  cmd->add_option("--site", args->site, "Site folder: its mesh is the occluder for view sets");
  cmd->add_option("--map", args->map, "Prior map (map.ply): occluder without a site, initialisation points");
  cmd->add_option("--features", o.features.type, "Feature type: sift or orb")->capture_default_str();
  cmd->add_option("--max-features", o.features.max_features, "Features per frame")->capture_default_str();
  cmd->add_option("--analysis-scale", o.features.analysis_scale, "Resize factor before detection")->capture_default_str();
  cmd->add_option("--prior-position-sigma", o.refinement.bundle_adjustment.prior_position_sigma,
                  "RMS position error of poses.tum, metres")->capture_default_str();
  cmd->add_option("--prior-rotation-sigma", o.refinement.bundle_adjustment.prior_rotation_sigma_deg,
                  "RMS rotation error of poses.tum, degrees")->capture_default_str();
  cmd->add_option("--loss", o.refinement.bundle_adjustment.loss, "Robust loss: huber, cauchy or none")->capture_default_str();
  cmd->add_option("--solver", o.refinement.bundle_adjustment.linear_solver,
                  "auto (sparse_schur up to 200 images, iterative_schur above), sparse_schur, iterative_schur or sparse_normal_cholesky")->capture_default_str();
  cmd->add_flag("--refine-intrinsics", o.refinement.bundle_adjustment.refine_focal, "Also refine the focal length");
  cmd->add_flag("--refine-distortion", o.refinement.bundle_adjustment.refine_distortion,
                "Also refine the distortion coefficients");
  cmd->add_option("--scene-depth", o.matching.scene_depth, "Typical distance to the structures, metres")->capture_default_str();
  cmd->callback([args] {
    RequireExisting(args->log, "--log");
    if (!args->keep.empty()) RequireExisting(args->keep, "--keep");
    if (!args->instances.empty()) RequireExisting(args->instances, "--instances");
    args->options.site = args->site;
    args->options.map = args->map;
    const std::filesystem::path keep = args->keep, instances = args->instances;
    const nlohmann::json metrics = RunRefine(args->options, args->log, args->keep.empty() ? nullptr : &keep,
                                             args->instances.empty() ? nullptr : &instances, args->out);
    std::cout << "refined " << metrics["refined"].get<int>() << " of " << metrics["kept_by_triage"].get<int>()
              << " frames, mean reprojection error " << metrics["reprojection"]["mean_px"].get<double>()
              << " px; wrote " << args->out << "\n";
  });
}

MAVIS_COMMAND(60, Setup);

}  // namespace
}  // namespace mavis
