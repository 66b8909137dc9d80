// VGICP (flight/localization/vgicp.h) against PCL's GeneralizedIterativeClosestPoint on the same
// scan/map pairs: the `small` site, its prior maps (the survey's map.ply, with its drift, and the
// mesh sampled at 400 points/m², exact), 20 seeded LiDAR scans (Mid-360 model, one static
// 0.1 s frame each, from poses along the survey flight), each voxel-filtered at 0.2 m, and the same
// initial guess for both (the truth moved by 0.3 m / 5° in seeded directions). Per method: median
// time per registration (map preparation, done once, reported apart) and the error against the
// true pose. Writes benchmarks/results/vgicp.json.
// Run: build/benchmarks/flight/vgicp_benchmark [OUT.json]  (MAVIS_VGICP_PAIRS=20)
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/gicp.h>

#include "benchmarks/machine.h"
#include "capture/lidar.h"
#include "capture/survey.h"
#include "core/fs.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/stats.h"
#include "datasets/mesh_sampling.h"
#include "datasets/site_generator.h"
#include "flight/localization/vgicp.h"

namespace mavis {
namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

pcl::PointCloud<pcl::PointXYZ>::Ptr ToPcl(const std::vector<Eigen::Vector3f>& points) {
  auto cloud = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  cloud->reserve(points.size());
  for (const Eigen::Vector3f& p : points) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  return cloud;
}

std::vector<Eigen::Vector3f> VoxelFiltered(const std::vector<Eigen::Vector3f>& points, float leaf) {
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(ToPcl(points));
  grid.setLeafSize(leaf, leaf, leaf);
  pcl::PointCloud<pcl::PointXYZ> out;
  grid.filter(out);
  std::vector<Eigen::Vector3f> result;
  for (const pcl::PointXYZ& p : out) result.emplace_back(p.x, p.y, p.z);
  return result;
}

struct Pair {
  Rigid3d truth, guess;                  // map_from_scan
  std::vector<Eigen::Vector3f> scan;     // sensor frame, voxel-filtered
};

Rigid3d FromMatrix(const Eigen::Matrix4f& m) {
  const Eigen::Matrix3d r = m.topLeftCorner<3, 3>().cast<double>();
  return {Eigen::Quaterniond(r), m.topRightCorner<3, 1>().cast<double>()};
}

struct Errors {
  std::vector<double> seconds, metres, degrees;
  int iterations = 0, converged = 0;
  nlohmann::json Summary(double ok_m, double ok_deg) const {
    int ok = 0;
    for (std::size_t i = 0; i < metres.size(); ++i) ok += metres[i] < ok_m && degrees[i] < ok_deg;
    return {{"median_seconds", Quantile(seconds, 0.5)},
            {"max_seconds", *std::max_element(seconds.begin(), seconds.end())},
            {"median_translation_error_m", Quantile(metres, 0.5)},
            {"max_translation_error_m", *std::max_element(metres.begin(), metres.end())},
            {"median_rotation_error_deg", Quantile(degrees, 0.5)},
            {"max_rotation_error_deg", *std::max_element(degrees.begin(), degrees.end())},
            {"within_5cm_1deg", ok},
            {"converged", converged},
            {"mean_iterations", double(iterations) / double(seconds.size())}};
  }
  void Add(double s, const Rigid3d& estimate, const Rigid3d& truth, int its, bool ok) {
    converged += ok;
    seconds.push_back(s);
    metres.push_back((estimate.translation - truth.translation).norm());
    degrees.push_back(RotationAngleDeg(estimate.rotation, truth.rotation));
    iterations += its;
  }
};

nlohmann::json RunMap(const std::string& name, const std::vector<Eigen::Vector3f>& map, const std::vector<Pair>& pairs) {
  nlohmann::json out = {{"map", name}, {"map_points", map.size()}};
  // VGICP: the voxel map once, then each scan, with 2 threads and serially.
  auto start = Clock::now();
  const VgicpOptions options;
  const VgicpTargetMap target(map, options);
  out["vgicp_map_seconds"] = Seconds(start);
  out["vgicp_voxels"] = target.num_voxels();
  VgicpOptions serial_options = options;
  serial_options.num_threads = 1;
  const VgicpTargetMap serial_target(map, serial_options);
  Errors vgicp, vgicp_serial, gicp;
  for (const Pair& p : pairs) {
    start = Clock::now();
    const VgicpResult r = Register(target, p.scan, p.guess);
    vgicp.Add(Seconds(start), r.target_from_source, p.truth, r.iterations, r.converged);
    start = Clock::now();
    const VgicpResult s = Register(serial_target, p.scan, p.guess);
    vgicp_serial.Add(Seconds(start), s.target_from_source, p.truth, s.iterations, s.converged);
  }
  // The voxel edge: accuracy against time (2 threads), the rest at the defaults.
  for (const double voxel : {0.25, 0.3, 0.4, 0.5}) {
    VgicpOptions sweep_options = options;
    sweep_options.voxel_size = voxel;
    const VgicpTargetMap sweep_target(map, sweep_options);
    Errors sweep;
    for (const Pair& p : pairs) {
      start = Clock::now();
      const VgicpResult r = Register(sweep_target, p.scan, p.guess);
      sweep.Add(Seconds(start), r.target_from_source, p.truth, r.iterations, r.converged);
    }
    nlohmann::json row = sweep.Summary(0.05, 1.0);
    row["voxel_size"] = voxel;
    out["vgicp_voxel_sweep"].push_back(row);
  }
  // PCL GICP: target set once (its kd-tree now, its covariances at the first align, then cached).
  pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> pcl_gicp;
  pcl_gicp.setMaxCorrespondenceDistance(1.0);
  start = Clock::now();
  pcl_gicp.setInputTarget(ToPcl(map));
  double pcl_map_seconds = Seconds(start);
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const Pair& p = pairs[i];
    pcl_gicp.setInputSource(ToPcl(p.scan));
    if (i == 0) {  // the target's covariances: timed with the map preparation, not per registration
      pcl::PointCloud<pcl::PointXYZ> aligned;
      start = Clock::now();
      pcl_gicp.align(aligned, p.guess.ToMatrix().cast<float>());
      pcl_map_seconds += Seconds(start);
      pcl_gicp.setInputSource(ToPcl(p.scan));
    }
    pcl::PointCloud<pcl::PointXYZ> aligned;
    start = Clock::now();
    pcl_gicp.align(aligned, p.guess.ToMatrix().cast<float>());
    gicp.Add(Seconds(start), FromMatrix(pcl_gicp.getFinalTransformation()), p.truth, pcl_gicp.nr_iterations_,
             pcl_gicp.hasConverged());
  }
  out["pcl_gicp_map_seconds_incl_first_align"] = pcl_map_seconds;
  out["vgicp_2_threads"] = vgicp.Summary(0.05, 1.0);
  out["vgicp_serial"] = vgicp_serial.Summary(0.05, 1.0);
  out["pcl_gicp"] = gicp.Summary(0.05, 1.0);
  out["speedup_median_2_threads"] = Quantile(gicp.seconds, 0.5) / Quantile(vgicp.seconds, 0.5);
  out["speedup_median_serial"] = Quantile(gicp.seconds, 0.5) / Quantile(vgicp_serial.seconds, 0.5);
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    out["pairs"].push_back({{"scan_points", pairs[i].scan.size()},
                            {"vgicp_seconds", vgicp.seconds[i]}, {"vgicp_error_m", vgicp.metres[i]}, {"vgicp_error_deg", vgicp.degrees[i]},
                            {"pcl_seconds", gicp.seconds[i]}, {"pcl_error_m", gicp.metres[i]}, {"pcl_error_deg", gicp.degrees[i]}});
  }
  std::printf("%s map (%zu points): VGICP %.1f ms (serial %.1f ms), %.2f cm / %.3f deg median; PCL GICP %.1f ms, %.2f cm / %.3f deg; %.1fx\n",
              name.c_str(), map.size(), 1e3 * Quantile(vgicp.seconds, 0.5), 1e3 * Quantile(vgicp_serial.seconds, 0.5), 100 * Quantile(vgicp.metres, 0.5),
              Quantile(vgicp.degrees, 0.5), 1e3 * Quantile(gicp.seconds, 0.5), 100 * Quantile(gicp.metres, 0.5), Quantile(gicp.degrees, 0.5),
              out["speedup_median_2_threads"].get<double>());
  return out;
}

}  // namespace
}  // namespace mavis

int main(int argc, char** argv) {
  using namespace mavis;
  InitLogging({});
  SetNumThreads(2);
  const std::string out_path = argc > 1 ? argv[1] : std::string(MAVIS_SOURCE_DIR) + "/benchmarks/results/vgicp.json";
  const int num_pairs = std::getenv("MAVIS_VGICP_PAIRS") ? std::atoi(std::getenv("MAVIS_VGICP_PAIRS")) : 20;
  nlohmann::json result;
  result["machine"] = {{"cpu", CpuModel()},
                       {"cores", std::thread::hardware_concurrency()},
                       {"threads_used", NumThreads()},
                       {"load_average_at_start", LoadAverage()}};
  result["command"] = "build-vgicp/benchmarks/flight/vgicp_benchmark  (MAVIS_VGICP_PAIRS=20)";

  SiteOptions site_options;
  site_options.preset = "small";
  site_options.texture_size = 64;  // geometry only
  const Site site = GenerateSite(site_options);
  const SurveyResult survey = RunSurvey(site, SurveyOptions{});
  MeshSamplingOptions sampling;
  sampling.density = 400;
  const LabelledCloud mesh_map = SampleSite(site, sampling);

  LidarOptions lidar_options;
  lidar_options.seed = 7;
  const Lidar lidar(site, lidar_options);
  std::mt19937_64 rng(2024);
  std::uniform_real_distribution<double> when(survey.truth.start_time(), survey.truth.end_time());
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<Pair> pairs;
  for (int k = 0; k < num_pairs; ++k) {
    const double t = when(rng);
    Pair p;
    p.truth = survey.truth.Sample(t);  // the sensor at the body origin, z up: static for the frame
    const LidarFrame frame = lidar.Scan(Trajectory({t, t + 1.0}, {p.truth, p.truth}), t);
    p.scan = VoxelFiltered(frame.points, 0.2f);
    const Eigen::Vector3d axis = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
    const Eigen::Vector3d dir = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
    p.guess = Rigid3d(p.truth.rotation * Eigen::Quaterniond(Eigen::AngleAxisd(5.0 * M_PI / 180.0, axis)),
                      p.truth.translation + 0.3 * dir);
    pairs.push_back(std::move(p));
  }
  result["scans"] = {{"pairs", num_pairs}, {"initial_error", {0.3, 5.0}}, {"scan_voxel_m", 0.2}, {"preset", "small"}};
  const VgicpOptions defaults;
  result["vgicp_options"] = {{"voxel_size", defaults.voxel_size}, {"lambda", defaults.lambda},
                             {"num_neighbors", defaults.num_neighbors}, {"correspondence_voxels", defaults.correspondence_voxels},
                             {"max_iterations", defaults.max_iterations}};
  result["pcl_gicp_options"] = {{"max_correspondence_distance", 1.0}, {"note", "PCL 1.13 defaults otherwise (k = 20, 200 iterations, epsilon 5e-4); single-threaded"}};
  result["maps"].push_back(RunMap("survey", survey.map.points, pairs));
  result["maps"].push_back(RunMap("mesh", mesh_map.points, pairs));
  result["machine"]["load_average_at_end"] = LoadAverage();
  WriteFileAtomic(out_path, result.dump(2) + "\n");
  std::printf("wrote %s\n", out_path.c_str());
  return 0;
}
