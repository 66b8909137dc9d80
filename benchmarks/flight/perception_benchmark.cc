// End-to-end benchmark of the segment stage on survey maps of the `paper` preset (seeds 1-5):
// our metrics, PCL's ProgressiveMorphologicalFilter as the ground-filter peer on the same maps,
// and the time to segment a 5-million-point map on 2 threads. Writes one JSON file.
#include <array>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <filesystem>
#include <iostream>
#include <map>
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

// PCL's ProgressiveMorphologicalFilter as the ground-filter peer. PMF searches a box of
// the window size around every point in every round, so it runs on the map thinned to one
// point per `leaf` voxel, with windows up to `max_window` (cell 0.5 m: 1.5, 2.5, 4.5 m for
// 4 m; the clutter footprints of the hall are below 4 m); every map point takes the decision
// of its voxel's point.
struct PmfParameters {
  double leaf = 0.2, cell = 0.5, max_window = 4.0, slope = 1.0, initial_distance = 0.1, max_distance = 0.5;
};

nlohmann::json PmfGround(const LabelledCloud& map, const PmfParameters& p) {
  const auto start = Clock::now();
  auto cloud = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  for (const auto& q : map.points) {
    if (q.allFinite()) cloud->push_back(pcl::PointXYZ(q.x(), q.y(), q.z()));
  }
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(cloud);
  grid.setLeafSize(p.leaf, p.leaf, p.leaf);
  grid.setSaveLeafLayout(true);
  auto thin = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  grid.filter(*thin);
  pcl::ProgressiveMorphologicalFilter<pcl::PointXYZ> pmf;
  pmf.setInputCloud(thin);
  pmf.setMaxWindowSize(static_cast<int>(p.max_window));
  pmf.setSlope(static_cast<float>(p.slope));
  pmf.setInitialDistance(static_cast<float>(p.initial_distance));
  pmf.setMaxDistance(static_cast<float>(p.max_distance));
  pmf.setCellSize(static_cast<float>(p.cell));
  pcl::Indices ground;
  pmf.extract(ground);
  std::vector<std::uint8_t> thin_ground(thin->size(), 0);
  for (int i : ground) thin_ground[i] = 1;
  double tp = 0, predicted = 0, truth = 0;
  for (std::size_t i = 0; i < map.size(); ++i) {
    const auto& q = map.points[i];
    const int k = q.allFinite() ? grid.getCentroidIndex(pcl::PointXYZ(q.x(), q.y(), q.z())) : -1;
    const bool g = k >= 0 && thin_ground[k];
    const bool t = map.label[i] == static_cast<std::uint8_t>(Label::kGround);
    tp += g && t, predicted += g, truth += t;
  }
  const double seconds = Since(start);
  const double precision = predicted > 0 ? tp / predicted : 1.0, recall = truth > 0 ? tp / truth : 1.0;
  return {{"precision", precision}, {"recall", recall},
          {"f1", precision + recall > 0 ? 2 * precision * recall / (precision + recall) : 0.0},
          {"seconds", seconds}, {"thinned_points", thin->size()},
          {"parameters", {{"leaf", p.leaf}, {"cell_size", p.cell}, {"max_window_size", p.max_window},
                          {"slope", p.slope}, {"initial_distance", p.initial_distance},
                          {"max_distance", p.max_distance}}}};
}

}  // namespace
}  // namespace mavis

int main(int argc, char** argv) {
  using namespace mavis;
  std::string out = "benchmarks/results/perception.json";
  std::string maps = "/tmp/perception_maps";  // survey<N>/map.ply per seed (see docs/perception.md)
  int first = 1, last = 5;
  bool pmf = true, speed = true, segment = true;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--out" && i + 1 < argc) out = argv[++i];
    else if (a == "--maps" && i + 1 < argc) maps = argv[++i];
    else if (a == "--seeds" && i + 1 < argc) last = std::stoi(argv[++i]);
    else if (a == "--seed" && i + 1 < argc) first = last = std::stoi(argv[++i]);
    else if (a == "--no-pmf") pmf = false;
    else if (a == "--no-speed") speed = false;
    else if (a == "--pmf-only") segment = false, speed = false;
    else {
      std::cerr << "usage: perception_benchmark [--out JSON] [--maps DIR] [--seeds N | --seed N] [--no-pmf] [--no-speed]\n";
      return 2;
    }
  }
  nlohmann::json result;
  result["machine"] = {{"cpu", CpuModel()}, {"cores", Shell("nproc")}, {"load_average", LoadAverage()}};
  std::string command = "perception_benchmark";
  for (int i = 1; i < argc; ++i) command += std::string(" ") + argv[i];
  result["command"] = command;
  result["maps"] = "mavis site generate --preset paper --seed N --out site<N>; mavis survey --site site<N> --out " +
                   maps + "/survey<N> (map.ply: x y z label instance)";
  SetNumThreads(2);
  const SegmentOptions options;
  const PmfParameters pmf_parameters;
  nlohmann::json runs = nlohmann::json::array();
  std::map<std::string, std::vector<double>> values;
  for (int seed = first; seed <= last; ++seed) {
    const std::filesystem::path path = std::filesystem::path(maps) / ("survey" + std::to_string(seed)) / "map.ply";
    if (!std::filesystem::exists(path)) {
      std::cerr << path << " is missing; skipping seed " << seed << "\n";
      continue;
    }
    const LabelledCloud map = ReadCloud(path);
    nlohmann::json run;
    run["seed"] = seed;
    run["points"] = map.size();
    if (!segment) {
      run["pmf_ground"] = PmfGround(map, pmf_parameters);
      std::cerr << run.dump() << "\n";
      runs.push_back(run);
      continue;
    }
    const auto t = Clock::now();
    const Segmentation s = Segment(options, map.points);
    const double seconds = Since(t);
    if (const char* dump = std::getenv("PERCEPTION_DUMP")) {
      WriteCloud(std::string(dump) + std::to_string(seed) + ".ply", LabelledCloud{map.points, s.label, s.instance});
    }
    run["seconds"] = seconds;
    run["timings"] = s.timings;
    const nlohmann::json m = SegmentMetrics(s.label, s.instance, map.label, map.instance);
    run["metrics"] = m;
    for (const char* cls : {"ground", "roof", "column", "wall"}) {
      for (const char* k : {"precision", "recall", "f1"}) values[std::string(cls) + "_" + k].push_back(m[cls][k]);
    }
    values["wall_extraction_ratio"].push_back(m["wall_extraction_ratio"]);
    values["seconds"].push_back(seconds);
    values["csf_seconds"].push_back(s.timings["csf"]);
    if (pmf) {
      run["pmf_ground"] = PmfGround(map, pmf_parameters);
      values["pmf_ground_f1"].push_back(run["pmf_ground"]["f1"]);
      values["pmf_seconds"].push_back(run["pmf_ground"]["seconds"]);
    }
    std::cerr << run.dump() << "\n";
    runs.push_back(run);
    result["paper_survey"] = runs;
    WriteFileAtomic(out, result.dump(1) + "\n");  // partial results survive an interrupted run
  }
  nlohmann::json mean;
  for (const auto& [key, v] : values) {
    double sum = 0, lo = v.empty() ? 0 : v[0];
    for (double x : v) sum += x, lo = std::min(lo, x);
    mean[key] = v.empty() ? 0.0 : sum / static_cast<double>(v.size());
    mean["min_" + key] = lo;
  }
  result["paper_survey_mean"] = mean;
  // Speed: a 5-million-point map of the same building (mesh samples) on 2 threads.
  if (speed) {
    LabelledCloud map = PaperMap(1, 400.0);
    const double density = 400.0 * 5e6 / static_cast<double>(map.size());
    map = PaperMap(1, density);
    const auto t = Clock::now();
    const Segmentation s = Segment(options, map.points);
    result["speed"] = {{"points", map.size()}, {"threads", 2}, {"seconds", Since(t)}, {"timings", s.timings},
                       {"metrics", SegmentMetrics(s.label, s.instance, map.label, map.instance)}};
  }
  WriteFileAtomic(out, result.dump(1) + "\n");
  std::cout << result.dump(1) << "\n";
  return 0;
}
