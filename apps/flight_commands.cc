// `mavis plan` and `mavis fly`: scan paths, and the closed-loop mission over them (flight/mission/).
#include <filesystem>
#include <map>
#include <memory>
#include <sstream>
#include <tuple>

#include <spdlog/spdlog.h>

#include "apps/command.h"
#include "core/error.h"
#include "core/fs.h"
#include "datasets/point_cloud.h"
#include "datasets/site.h"
#include "flight/mission/fly.h"
#include "flight/mission/plan_stage.h"
#include "flight/planning/voxel_map.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

struct PlanCommandOptions {
  std::string site, instances, out, map, camera, start;
  PlanOptions plan;
};

void RunPlan(const PlanCommandOptions& o) {
  RequireExisting(o.site, "--site");
  const fs::path instances_file = o.instances.empty() ? fs::path(o.site) / "site.json" : fs::path(o.instances);
  RequireExisting(instances_file.string(), "--instances");
  Camera camera = DefaultPlanCamera();
  if (!o.camera.empty()) {
    const std::vector<double> c = ParseNumbers(o.camera, 6, "--camera");
    camera = Camera::Pinhole(static_cast<int>(c[0]), static_cast<int>(c[1]), c[2], c[3], c[4], c[5]);
  }
  PlanOptions options = o.plan;
  if (!o.start.empty()) {
    const std::vector<double> s = ParseNumbers(o.start, 3, "--start");
    options.has_start = true;
    options.start = Eigen::Vector3d(s[0], s[1], s[2]);
  }
  if (!o.map.empty()) RequireExisting(o.map, "--map");
  PlanFromFiles(options, camera, o.site, instances_file, o.map, o.out);
}

void Setup(CLI::App& app) {
  auto opts = std::make_shared<PlanCommandOptions>();
  auto* cmd = app.add_subcommand("plan", "Scan paths for the column and wall instances (paths/<id>.tum, plan.json)");
  cmd->add_option("--site", opts->site, "Site folder (site.json; mesh.ply when no prior map)")->required();
  cmd->add_option("--instances", opts->instances, "instances.json from segment (default: the site's site.json)");
  cmd->add_option("--out", opts->out, "Output folder")->required()->check(OutputDir());
  cmd->add_option("--map", opts->map, "Prior map PLY (default SITE/../survey/map.ply if present, else mesh samples)");
  cmd->add_option("--camera", opts->camera, "Pinhole camera W,H,FX,FY,CX,CY (default 1280,960,900,900,640,480)");
  cmd->add_option("--gsd", opts->plan.scan.gsd_mm_per_px, "Target ground sample distance, mm/px")->capture_default_str();
  cmd->add_option("--distance", opts->plan.scan.shooting_distance, "Shooting distance D in metres (overrides --gsd)");
  cmd->add_option("--overlap", opts->plan.scan.overlap_turns, "Overlap between spiral turns / wall rows")
      ->capture_default_str();
  cmd->add_option("--ground-margin", opts->plan.scan.ground_margin, "Safe band: lowest flight above the ground, metres")
      ->capture_default_str();
  cmd->add_option("--roof-margin", opts->plan.scan.roof_margin, "Safe band: highest flight below the roof, metres")
      ->capture_default_str();
  cmd->add_option("--inflation", opts->plan.inflation, "World model inflation, metres")->capture_default_str();
  cmd->add_option("--start", opts->start, "Mission start X,Y,Z (default: the first instance's entry)");
  cmd->callback([opts] {
    opts->plan.scan.overlap_strips = opts->plan.scan.overlap_turns;
    RunPlan(*opts);
  });
}

MAVIS_COMMAND(40, Setup);

struct FlyCommandOptions {
  std::string site, plan, out, instances, classes, pose_noise = "0,0";
  FlyOptions fly;
};

void SetupFly(CLI::App& app) {
  auto o = std::make_shared<FlyCommandOptions>();
  auto* cmd = app.add_subcommand("fly", "Closed-loop mission over a plan: exploration and scans -> capture log");
  cmd->add_option("--site", o->site, "Site folder")->required();
  cmd->add_option("--plan", o->plan, "Plan folder (plan.json, paths/)")->required();
  cmd->add_option("--out", o->out, "Output capture log folder")->required()->check(OutputDir());
  cmd->add_option("--instances", o->instances, "Fly only these instance ids, comma-separated");
  cmd->add_option("--classes", o->classes, "Fly only these classes (column,wall)");
  cmd->add_option("--max", o->fly.max_instances, "At most this many instances (plan order)")->capture_default_str();
  cmd->add_option("--map", o->fly.map, "Prior map PLY (default SITE/../survey/map.ply, else mesh samples)");
  cmd->add_option("--camera-scale", o->fly.camera_scale, "Plan camera resolution factor")->capture_default_str();
  cmd->add_option("--width", o->fly.capture.width, "Image width (overrides --camera-scale, with --height, --hfov)");
  cmd->add_option("--height", o->fly.capture.height, "Image height");
  cmd->add_option("--hfov", o->fly.capture.hfov_deg, "Horizontal field of view with --width/--height, degrees");
  cmd->add_option("--fps", o->fly.capture.fps, "Camera frames per second during scans")->capture_default_str();
  cmd->add_option("--subframes", o->fly.capture.subframes, "Renders per exposure (motion blur)")->capture_default_str();
  cmd->add_option("--exposure", o->fly.capture.exposure, "Exposure, seconds")->capture_default_str();
  cmd->add_option("--pose-noise", o->pose_noise, "Error of poses.tum: RMS METRES,DEGREES")->capture_default_str();
  cmd->add_option("--seed", o->fly.capture.seed, "Seed of images, sensors and gusts")
      ->capture_default_str()
      ->check(AtLeast(0));
  cmd->add_option("--transit-speed", o->fly.transit_speed, "m/s between instances")->capture_default_str();
  cmd->add_option("--scan-speed", o->fly.scan_speed, "m/s along scan paths")->capture_default_str();
  cmd->add_option("--inflation", o->fly.inflation, "World model inflation, metres")->capture_default_str();
  cmd->add_option("--tau", o->fly.exploration.tau, "Exploration rate before scanning")->capture_default_str();
  cmd->add_flag("!--no-explore", o->fly.explore, "Skip exploration");
  cmd->add_flag("--lidar", o->fly.capture.lidar, "Write LiDAR frames into the log (large)");
  cmd->add_flag("!--no-imu", o->fly.capture.imu, "Do not write imu.csv");
  cmd->add_option("--estimator", o->fly.estimator,
                  "What the vehicle flies on: truth, or eskf (IMU + LiDAR against the prior map)")
      ->capture_default_str()
      ->check(CLI::IsMember({"truth", "eskf"}));
  cmd->add_option("--fault-action", o->fly.fault_action, "On an estimator fault: hold, or land")
      ->capture_default_str()
      ->check(CLI::IsMember({"hold", "land"}));
  cmd->add_option("--lidar-dropout-start", o->fly.lidar_dropout_start,
                  "Fault injection: the LiDAR returns nothing from this flight time, s (< 0: never)")
      ->capture_default_str();
  cmd->add_option("--lidar-dropout-seconds", o->fly.lidar_dropout_seconds, "Fault injection: for this long, s")
      ->capture_default_str();
  cmd->callback([o] {
    RequireExisting(o->site, "--site");
    RequireExisting(o->plan, "--plan");
    FlyOptions fly = o->fly;
    if (!o->instances.empty()) fly.instances = ParseIds(o->instances, "--instances");
    std::stringstream ss(o->classes);
    for (std::string c; std::getline(ss, c, ',');)
      if (!c.empty()) fly.classes.push_back(c);
    std::tie(fly.capture.pose_noise_m, fly.capture.pose_noise_deg) = ParseMetresDegrees(o->pose_noise, "fly: --pose-noise");
    RunFly(fly, o->site, o->plan, o->out);
  });
}

MAVIS_COMMAND(41, SetupFly);

}  // namespace
}  // namespace mavis
