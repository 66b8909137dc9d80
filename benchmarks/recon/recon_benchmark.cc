// Refinement accuracy and wall time: the synthetic orbit, or a capture log with poses_gt.tum
// (`--log`, the refine stage end to end). Rows are merged by name into the JSON file
// (benchmarks/results/recon.json), so COLMAP's rows (colmap_compare.sh) sit beside ours.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <thread>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "recon/pose_refinement.h"
#include "recon/refine.h"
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

nlohmann::json SyntheticRow(const SyntheticSceneOptions& scene_options, const PoseRefinementOptions& options) {
  SyntheticScene scene = MakeSyntheticScene(scene_options);
  Reconstruction& rec = scene.reconstruction;
  const nlohmann::json prior = PoseErrors(rec, scene.true_cam_from_world);
  const auto start = std::chrono::steady_clock::now();
  const PoseRefinementResult result = RefinePoses(options, rec);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return {{"name", "mavis_synthetic_orbit"},
          {"images", rec.images.size()},
          {"points", rec.points.size()},
          {"solver", options.bundle_adjustment.linear_solver},
          {"prior", prior},
          {"refined", PoseErrors(rec, scene.true_cam_from_world)},
          {"reprojection", result.reprojection.ToJson()},
          {"rounds", result.rounds.size()},
          {"wall_seconds", seconds}};
}

nlohmann::json LogRow(const std::string& name, const std::filesystem::path& log, const std::filesystem::path& keep,
                      const std::filesystem::path& out, const RefineOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  const nlohmann::json m = RunRefine(options, log, keep.empty() ? nullptr : &keep, nullptr, out);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  MAVIS_CHECK_INPUT(m.contains("accuracy"), "{}: the log has no poses_gt.tum to measure against", log.string());
  return {{"name", name},
          {"log", std::filesystem::absolute(log).string()},
          {"options", nlohmann::json(options)},
          {"candidate_pairs", m["candidate_pairs"]},
          {"verified_pairs", m["verified_pairs"]},
          {"refined_aligned", m["accuracy"].value("refined_aligned", nlohmann::json())},
          {"rounds", m["refinement"]["rounds"]},
          {"images", m["kept_by_triage"]},
          {"refined_images", m["refined"]},
          {"points", m["points"]},
          {"prior", m["accuracy"]["prior"]},
          {"refined", m["accuracy"]["refined"]},
          {"reprojection", m["reprojection"]},
          {"stage_seconds", m["seconds"]},
          {"wall_seconds", seconds}};
}

}  // namespace
}  // namespace mavis

int main(int argc, char** argv) {
  using namespace mavis;
  CLI::App app("recon benchmark: synthetic orbit or a capture log with ground truth");
  SyntheticSceneOptions scene_options;
  RefineOptions refine;
  std::string out = "benchmarks/results/recon.json", log, keep, name, refine_out;
  bool verbose = false;
  std::string options_json;
  app.add_option("--rings", scene_options.rings);
  app.add_option("--cameras-per-ring", scene_options.cameras_per_ring);
  app.add_option("--points", scene_options.num_points);
  app.add_option("--floor-points", scene_options.num_floor_points);
  app.add_option("--seed", scene_options.seed);
  app.add_option("--solver", refine.refinement.bundle_adjustment.linear_solver);
  app.add_option("--log", log, "Capture log with poses_gt.tum: run the refine stage on it");
  app.add_option("--keep", keep, "Keep-list of frame ids for --log (default: all frames)");
  app.add_option("--name", name, "Row name for --log (default mavis_<log folder name>)");
  app.add_option("--refine-out", refine_out, "Where the refine stage writes for --log (default: a temp folder)");
  app.add_option("--out", out, "JSON file; rows of the same name are replaced, others kept");
  app.add_option("--options", options_json,
                 "RefineOptions as JSON, merged over the defaults, e.g. '{\"matching\": {\"max_pairs_per_image\": 4}}'");
  app.add_flag("-v", verbose);
  CLI11_PARSE(app, argc, argv);
  if (!options_json.empty()) {
    nlohmann::json merged = refine;
    const nlohmann::json given = nlohmann::json::parse(options_json, nullptr, false);
    MAVIS_CHECK_INPUT(given.is_object(), "--options: '{}' is not a JSON object", options_json);
    merged.merge_patch(given);
    refine = merged.get<RefineOptions>();
  }
  if (verbose) spdlog::set_level(spdlog::level::debug);

  const std::string load_start = LoadAverage();
  nlohmann::json row;
  if (log.empty()) {
    row = SyntheticRow(scene_options, refine.refinement);
  } else {
    if (name.empty()) name = "mavis_" + std::filesystem::path(log).filename().string();
    const std::filesystem::path dir = refine_out.empty()
                                          ? std::filesystem::temp_directory_path() / ("mavis_recon_bench_" + name)
                                          : std::filesystem::path(refine_out);
    std::filesystem::remove_all(dir);
    row = LogRow(name, log, keep, dir, refine);
  }
  row["load_average_start"] = load_start;
  row["load_average"] = LoadAverage();
  nlohmann::json doc = nlohmann::json::object();
  if (std::filesystem::is_regular_file(out)) doc = nlohmann::json::parse(ReadTextFile(out), nullptr, false);
  if (!doc.is_object() || !doc.contains("results") || !doc["results"].is_array()) doc = {{"results", nlohmann::json::array()}};
  nlohmann::json& rows = doc["results"];
  for (auto it = rows.begin(); it != rows.end();) it = (*it)["name"] == row["name"] ? rows.erase(it) : it + 1;
  rows.push_back(row);
  doc["machine"] = {{"cpu", CpuModel()}, {"cores", std::thread::hardware_concurrency()}};
  std::printf("%s\n", row.dump(2).c_str());
  WriteFileAtomic(out, doc.dump(2) + "\n");
  return 0;
}
