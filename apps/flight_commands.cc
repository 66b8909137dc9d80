// `mavis plan`: scan paths for the column and wall instances of a site (flight/mission/plan_stage.h).
#include <filesystem>
#include <map>
#include <memory>
#include <sstream>

#include <spdlog/spdlog.h>

#include "apps/command.h"
#include "core/error.h"
#include "core/fs.h"
#include "datasets/mesh_sampling.h"
#include "datasets/point_cloud.h"
#include "datasets/site.h"
#include "flight/mission/plan_stage.h"
#include "flight/planning/voxel_map.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

struct PlanCommandOptions {
  std::string site, instances, out, map, camera = "1280,960,900,900,640,480", start;
  PlanOptions plan;
};

std::vector<double> ParseNumbers(const std::string& text, std::size_t count, const std::string& flag) {
  std::vector<double> values;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      values.push_back(std::stod(item));
    } catch (const std::exception&) {
      ThrowInput("{}: '{}' is not a number in '{}'", flag, item, text);
    }
  }
  MAVIS_CHECK_INPUT(values.size() == count, "{}: expected {} comma-separated numbers, got '{}'", flag, count, text);
  return values;
}

std::vector<SiteInstance> ReadInstances(const fs::path& file) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ReadTextFile(file));
  } catch (const nlohmann::json::exception& e) {
    ThrowInput("{}: not valid JSON ({})", file.string(), e.what());
  }
  MAVIS_CHECK_INPUT(j.contains("instances") && j["instances"].is_array(), "{}: missing array 'instances'",
                    file.string());
  std::vector<SiteInstance> out;
  for (std::size_t i = 0; i < j["instances"].size(); ++i)
    out.push_back(InstanceFromJson(j["instances"][i], file.string() + ": instances[" + std::to_string(i) + "]"));
  return out;
}

void RunPlan(const PlanCommandOptions& o) {
  const fs::path site_dir(o.site);
  RequireExisting(o.site, "--site");
  const fs::path instances_file = o.instances.empty() ? site_dir / "site.json" : fs::path(o.instances);
  RequireExisting(instances_file.string(), "--instances");
  const std::vector<SiteInstance> instances = ReadInstances(instances_file);
  const std::vector<double> c = ParseNumbers(o.camera, 6, "--camera");
  const Camera camera = Camera::Pinhole(static_cast<int>(c[0]), static_cast<int>(c[1]), c[2], c[3], c[4], c[5]);
  PlanOptions options = o.plan;
  if (!o.start.empty()) {
    const std::vector<double> s = ParseNumbers(o.start, 3, "--start");
    options.has_start = true;
    options.start = Eigen::Vector3d(s[0], s[1], s[2]);
  }
  options.Check();
  // Prior map: --map, else the survey's map.ply beside the site, else points sampled on the mesh.
  fs::path map_file = o.map;
  if (map_file.empty() && fs::exists(site_dir.parent_path() / "survey" / "map.ply"))
    map_file = site_dir.parent_path() / "survey" / "map.ply";
  LabelledCloud cloud;
  if (!map_file.empty()) {
    RequireExisting(map_file.string(), "--map");
    cloud = ReadCloud(map_file);
    spdlog::info("plan: prior map {} ({} points)", map_file.string(), cloud.size());
  } else {
    MeshSamplingOptions sampling;
    sampling.density = 100.0;
    cloud = SampleSite(ReadSite(site_dir), sampling);
    spdlog::info("plan: no prior map, sampled {} points on the site mesh", cloud.size());
  }
  // Wall points per instance: the segmentation beside the instances file, else the map's ids.
  LabelledCloud segments;
  const fs::path segments_file = instances_file.parent_path() / "segments.ply";
  if (fs::exists(segments_file)) segments = ReadCloud(segments_file);
  const LabelledCloud& labelled = segments.has_instances() ? segments : cloud;
  std::map<int, std::vector<Eigen::Vector3d>> instance_points;
  if (labelled.has_instances())
    for (std::size_t i = 0; i < labelled.size(); ++i)
      if (labelled.instance[i] >= 0) instance_points[labelled.instance[i]].push_back(labelled.points[i].cast<double>());
  std::vector<Eigen::Vector3d> points;
  points.reserve(cloud.size());
  double z_min = std::numeric_limits<double>::infinity(), z_max = -z_min;
  for (const auto& p : cloud.points) {
    points.push_back(p.cast<double>());
    z_min = std::min(z_min, points.back().z());
    z_max = std::max(z_max, points.back().z());
  }
  MAVIS_CHECK_INPUT(!points.empty(), "plan: the prior map has no points");
  const VoxelMap world = BuildWorldModel(points, options.resolution, options.inflation);
  const MissionPlan plan = PlanMission(instances, camera, instance_points, world, z_min, z_max, options);
  MAVIS_CHECK_INPUT(!plan.instances.empty(), "{}: no column or wall instances to plan for", instances_file.string());
  WritePlan(plan, camera, options, o.out);
  spdlog::info("plan: {} instances, scan {:.1f} m, transit {:.1f} m, D {:.2f} m -> {}", plan.instances.size(),
               plan.scan_length, plan.transit_length, plan.instances.front().path.distance, o.out);
}

void Setup(CLI::App& app) {
  auto opts = std::make_shared<PlanCommandOptions>();
  auto* cmd = app.add_subcommand("plan", "Scan paths for the column and wall instances (paths/<id>.tum, plan.json)");
  cmd->add_option("--site", opts->site, "Site folder (site.json; mesh.ply when no prior map)")->required();
  cmd->add_option("--instances", opts->instances, "instances.json from segment (default: the site's site.json)");
  cmd->add_option("--out", opts->out, "Output folder")->required();
  cmd->add_option("--map", opts->map, "Prior map PLY (default SITE/../survey/map.ply if present, else mesh samples)");
  cmd->add_option("--camera", opts->camera, "Pinhole camera W,H,FX,FY,CX,CY")->capture_default_str();
  cmd->add_option("--gsd", opts->plan.scan.gsd_mm_per_px, "Target ground sample distance, mm/px")->capture_default_str();
  cmd->add_option("--distance", opts->plan.scan.shooting_distance, "Shooting distance D in metres (overrides --gsd)");
  cmd->add_option("--overlap", opts->plan.scan.overlap_turns, "Overlap between spiral turns / wall rows")
      ->capture_default_str();
  cmd->add_option("--inflation", opts->plan.inflation, "World model inflation, metres")->capture_default_str();
  cmd->add_option("--start", opts->start, "Mission start X,Y,Z (default: the first instance's entry)");
  cmd->callback([opts] {
    opts->plan.scan.overlap_strips = opts->plan.scan.overlap_turns;
    RunPlan(*opts);
  });
}

MAVIS_COMMAND(40, Setup);

}  // namespace
}  // namespace mavis
