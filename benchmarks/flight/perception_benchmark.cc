// End-to-end benchmark of the segment stage on the `paper` preset (seeds 1-5): our metrics,
// PCL's ProgressiveMorphologicalFilter as the ground-filter peer on the same maps, and the
// time to segment a 5-million-point map on 2 threads. Writes one JSON file.
#include <array>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <random>
#include <string>

#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/segmentation/progressive_morphological_filter.h>

#include "core/fs.h"
#include "core/parallel.h"
#include "datasets/mesh_sampling.h"
#include "datasets/point_cloud.h"
#include "datasets/site_generator.h"
#include "flight/perception/segment.h"
#include "benchmarks/machine.h"

namespace mavis {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }


// The site's surfaces sampled like a 5 cm voxel map (400 points/m^2), 2 cm Gaussian noise.
LabelledCloud PaperMap(int seed, double density) {
  SiteOptions site_options;
  site_options.preset = "paper";
  site_options.seed = seed;
  site_options.texture_size = 64;
  const Site site = GenerateSite(site_options);
  MeshSamplingOptions sampling;
  sampling.density = density;
  sampling.seed = seed;
  LabelledCloud cloud = SampleSite(site, sampling);
  std::mt19937 rng(seed);
  std::normal_distribution<float> noise(0.0f, 0.02f);
  for (auto& p : cloud.points) p += Eigen::Vector3f(noise(rng), noise(rng), noise(rng));
  return cloud;
}

// PMF on the map thinned to one point per `leaf` voxel (PMF is quadratic-ish in density);
// every map point takes the decision of its nearest thinned point via the voxel grid.
nlohmann::json PmfGround(const LabelledCloud& map, double leaf) {
  const auto start = Clock::now();
  auto cloud = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  for (const auto& p : map.points) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(cloud);
  grid.setLeafSize(leaf, leaf, leaf);
  grid.setSaveLeafLayout(true);
  auto thin = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  grid.filter(*thin);
  pcl::ProgressiveMorphologicalFilter<pcl::PointXYZ> pmf;
  pmf.setInputCloud(thin);
  pmf.setMaxWindowSize(20);
  pmf.setSlope(1.0f);
  pmf.setInitialDistance(0.1f);
  pmf.setMaxDistance(0.5f);
  pmf.setCellSize(0.5f);
  pcl::Indices ground;
  pmf.extract(ground);
  std::vector<std::uint8_t> thin_ground(thin->size(), 0);
  for (int i : ground) thin_ground[i] = 1;
  double tp = 0, predicted = 0, truth = 0;
  for (std::size_t i = 0; i < map.size(); ++i) {
    const int k = grid.getCentroidIndex((*cloud)[i]);
    const bool g = k >= 0 && thin_ground[k];
    const bool t = map.label[i] == 1;
    tp += g && t, predicted += g, truth += t;
  }
  const double seconds = Since(start);
  const double precision = predicted > 0 ? tp / predicted : 1.0, recall = truth > 0 ? tp / truth : 1.0;
  return {{"precision", precision}, {"recall", recall},
          {"f1", precision + recall > 0 ? 2 * precision * recall / (precision + recall) : 0.0},
          {"seconds", seconds}, {"thinned_points", thin->size()}, {"leaf", leaf}};
}

}  // namespace
}  // namespace mavis

int main(int argc, char** argv) {
  using namespace mavis;
  std::string out = "benchmarks/results/perception.json";
  int seeds = 5;
  bool pmf = true;
  std::string save_map;  // writes the seed-1 map (labelled) there and stops
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--out" && i + 1 < argc) out = argv[++i];
    else if (a == "--seeds" && i + 1 < argc) seeds = std::stoi(argv[++i]);
    else if (a == "--no-pmf") pmf = false;
    else if (a == "--save-map" && i + 1 < argc) save_map = argv[++i];
  }
  nlohmann::json result;
  result["machine"] = {{"cpu", CpuModel()},
                       {"cores", Shell("nproc")},
                       {"load_average", LoadAverage()}};
  result["command"] = "build/benchmarks/flight/perception_benchmark --out benchmarks/results/perception.json";
  SetNumThreads(2);
  const SegmentOptions options;
  nlohmann::json runs = nlohmann::json::array();
  for (int seed = 1; seed <= seeds; ++seed) {
    const LabelledCloud map = PaperMap(seed, std::getenv("PERCEPTION_DENSITY") ? std::atof(std::getenv("PERCEPTION_DENSITY")) : 400.0);
    if (!save_map.empty()) {
      WriteCloud(save_map, map);
      return 0;
    }
    const auto t = Clock::now();
    const Segmentation s = Segment(options, map.points);
    const double seconds = Since(t);
    if (const char* dump = std::getenv("PERCEPTION_DUMP")) WriteCloud(dump, LabelledCloud{map.points, s.label, s.instance});
    nlohmann::json run;
    run["seed"] = seed;
    run["points"] = map.size();
    run["seconds"] = seconds;
    run["timings"] = s.timings;
    run["metrics"] = SegmentMetrics(s.label, s.instance, map.label, map.instance);
    if (pmf) run["pmf_ground"] = PmfGround(map, 0.15);
    std::cerr << run.dump() << "\n";
    runs.push_back(run);
    result["paper"] = runs;
    WriteFileAtomic(out, result.dump(1) + "\n");  // partial results survive an interrupted run
  }
  result["paper"] = runs;
  // Speed: a 5-million-point map of the same building on 2 threads.
  {
    LabelledCloud map = PaperMap(1, 400.0);
    const double density = 400.0 * 5e6 / static_cast<double>(map.size());
    map = PaperMap(1, density);
    const auto t = Clock::now();
    const Segmentation s = Segment(options, map.points);
    result["speed"] = {{"points", map.size()}, {"threads", 2}, {"seconds", Since(t)}, {"timings", s.timings}};
  }
  WriteFileAtomic(out, result.dump(1) + "\n");
  std::cout << result.dump(1) << "\n";
  return 0;
}
