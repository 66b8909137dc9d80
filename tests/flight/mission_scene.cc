#include "tests/flight/mission_scene.h"

#include <map>

#include "datasets/site_generator.h"
#include "flight/mission/plan_stage.h"

namespace mavis {

namespace fs = std::filesystem;

fs::path PlanSmallSite(const fs::path& root) {
  SiteOptions site_options;
  site_options.texture_size = 64;
  const Site site = GenerateSite(site_options);
  const fs::path site_dir = root / "site";
  WriteSite(site_dir, site);
  const LabelledCloud cloud = LoadPriorMap(site_dir, "");
  std::vector<Eigen::Vector3d> points;
  std::map<int, std::vector<Eigen::Vector3d>> instance_points;
  double z_min = 1e9, z_max = -1e9;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    points.push_back(cloud.points[i].cast<double>());
    z_min = std::min(z_min, points.back().z()), z_max = std::max(z_max, points.back().z());
    if (cloud.has_instances() && cloud.instance[i] >= 0) instance_points[cloud.instance[i]].push_back(points.back());
  }
  PlanOptions options;
  const Camera camera = Camera::Pinhole(1280, 960, 900, 900, 640, 480);
  const VoxelMap world = BuildWorldModel(points, options.resolution, options.inflation);
  const MissionPlan plan = PlanMission(site.instances, camera, instance_points, world, points, z_min, z_max, options);
  WritePlan(plan, camera, options, root / "plan");
  return site_dir;
}

}  // namespace mavis
