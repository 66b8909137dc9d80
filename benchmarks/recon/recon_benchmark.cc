// Refinement accuracy and wall time on the synthetic orbit: writes benchmarks/results/recon.json.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <thread>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "core/fs.h"
#include "recon/pose_refinement.h"
#include "recon/synthetic.h"
#include "benchmarks/machine.h"

namespace mavis {
namespace {

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(q * v.size()))];
}

nlohmann::json PoseErrors(const Reconstruction& rec, const std::vector<Rigid3d>& truth) {
  std::vector<double> m, d;
  for (std::size_t i = 0; i < rec.images.size(); ++i) {
    m.push_back((rec.Centre(static_cast<int>(i)) - truth[i].Inverse().translation).norm());
    d.push_back(RotationAngleDeg(rec.images[i].cam_from_world.rotation, truth[i].rotation));
  }
  return {{"median_m", Percentile(m, 0.5)}, {"p95_m", Percentile(m, 0.95)},
          {"median_deg", Percentile(d, 0.5)}, {"p95_deg", Percentile(d, 0.95)}};
}


}  // namespace
}  // namespace mavis

int main(int argc, char** argv) {
  using namespace mavis;
  CLI::App app("recon benchmark on the synthetic orbit");
  SyntheticSceneOptions scene_options;
  PoseRefinementOptions options;
  std::string out = "benchmarks/results/recon.json";
  bool verbose = false;
  app.add_option("--rings", scene_options.rings);
  app.add_option("--cameras-per-ring", scene_options.cameras_per_ring);
  app.add_option("--points", scene_options.num_points);
  app.add_option("--floor-points", scene_options.num_floor_points);
  app.add_option("--seed", scene_options.seed);
  app.add_option("--solver", options.bundle_adjustment.linear_solver);
  app.add_option("--out", out);
  app.add_flag("-v", verbose);
  CLI11_PARSE(app, argc, argv);
  if (verbose) spdlog::set_level(spdlog::level::debug);

  SyntheticScene scene = MakeSyntheticScene(scene_options);
  Reconstruction& rec = scene.reconstruction;
  const nlohmann::json prior = PoseErrors(rec, scene.true_cam_from_world);
  const auto start = std::chrono::steady_clock::now();
  const PoseRefinementResult result = RefinePoses(options, rec);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  nlohmann::json row = {{"name", "mavis_synthetic_orbit"},
                        {"images", rec.images.size()},
                        {"points", rec.points.size()},
                        {"solver", options.bundle_adjustment.linear_solver},
                        {"prior", prior},
                        {"refined", PoseErrors(rec, scene.true_cam_from_world)},
                        {"reprojection", result.reprojection.ToJson()},
                        {"rounds", result.rounds.size()},
                        {"wall_seconds", seconds}};
  nlohmann::json doc = {{"machine", {{"cpu", CpuModel()}, {"cores", std::thread::hardware_concurrency()}}},
                        {"results", nlohmann::json::array({row})}};
  std::printf("%s\n", doc.dump(2).c_str());
  WriteFileAtomic(out, doc.dump(2) + "\n");
  return 0;
}
