// `mavis relocalize` as a user runs it: a kidnapped scan of the `small` site (simulated Mid-360,
// tilted sensor, gravity given in its frame) found in the site's map file; bad input refused in
// one line.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "capture/lidar.h"
#include "datasets/mesh_sampling.h"
#include "datasets/point_cloud.h"
#include "datasets/site_generator.h"
#include "tests/e2e/run_command.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

TEST(RelocalizeCli, FindsAKidnappedScanInTheMapFile) {
  if (!fs::exists(MAVIS_BINARY)) GTEST_SKIP() << MAVIS_BINARY << " is not built (target mavis_cli)";
  const fs::path dir = fs::temp_directory_path() / "mavis_relocalize_cli";
  fs::remove_all(dir);
  fs::create_directories(dir);
  SiteOptions site_options;
  site_options.texture_size = 64;
  const Site site = GenerateSite(site_options);
  MeshSamplingOptions sampling;
  sampling.density = 400;
  WriteCloud(dir / "map.ply", SampleSite(site, sampling));
  // Three 0.1 s frames at one pose: yaw 2 rad, tilted 3° about x, in the bay's free middle.
  const Rigid3d world_from_sensor(Eigen::Quaterniond(Eigen::AngleAxisd(2.0, Eigen::Vector3d::UnitZ()) *
                                                     Eigen::AngleAxisd(3 * M_PI / 180, Eigen::Vector3d::UnitX())),
                                  Eigen::Vector3d(8.0, 6.0, 1.8));
  LidarOptions lidar_options;
  lidar_options.seed = 5;
  const Lidar lidar(site, lidar_options);
  const Trajectory still({0.0, 10.0}, {world_from_sensor, world_from_sensor});
  LabelledCloud scan;
  for (int f = 0; f < 3; ++f) {
    const LidarFrame frame = lidar.Scan(still, 0.1 * f);
    scan.points.insert(scan.points.end(), frame.points.begin(), frame.points.end());
  }
  WriteCloud(dir / "scan.ply", scan);
  const Eigen::Vector3d g = world_from_sensor.rotation.inverse() * Eigen::Vector3d(0, 0, -1);
  const std::string gravity = std::to_string(g.x()) + "," + std::to_string(g.y()) + "," + std::to_string(g.z());
  const std::string base = "--quiet relocalize --map " + (dir / "map.ply").string() + " --scan " + (dir / "scan.ply").string();

  const test::CommandResult r = test::RunMavis(base + " --gravity " + gravity + " --out " + (dir / "pose.json").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream in(dir / "pose.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_TRUE(j["accepted"].get<bool>()) << j.dump();
  const auto& v = j["map_from_scan"];
  const Eigen::Vector3d t(v[0].get<double>(), v[1].get<double>(), v[2].get<double>());
  const Eigen::Quaterniond q(v[6].get<double>(), v[3].get<double>(), v[4].get<double>(), v[5].get<double>());
  EXPECT_LT((t - world_from_sensor.translation).norm(), 0.1) << j.dump();
  EXPECT_LT(q.angularDistance(world_from_sensor.rotation) * 180 / M_PI, 1.0) << j.dump();
  EXPECT_EQ(nlohmann::json::parse(r.out), j);

  for (const char* bad : {" --gravity 0,0,0", " --gravity 1,2", " --min-fitness 2"}) {
    const test::CommandResult e = test::RunMavis(base + bad);
    EXPECT_EQ(e.exit_code, 2) << bad << ": " << e.err;
    EXPECT_EQ(std::count(e.err.begin(), e.err.end(), '\n'), 1) << e.err;
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mavis
