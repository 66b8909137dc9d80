// Global relocalisation (flight/localization/relocalize.h) from kidnapped starts in the `paper` hall:
// seeded random poses in free space (x, y anywhere with 0.8 m clearance, flight height 1.5–3.5 m,
// any yaw, roll and pitch within ±5°), a short local map of simulated Mid-360 scans each (hovering:
// MAVIS_RELOC_FRAMES frames of 0.1 s at one pose, default 3), gravity from the true attitude tilted by 0.5° in a random direction (an
// estimator's attitude error). Against the survey's map.ply (with its drift) and the mesh sampled
// at 400 points/m² (exact). Per map: correct (within 0.1 m and 1° of the truth), rejected,
// wrong-but-accepted, and time per relocalisation. Writes benchmarks/results/relocalize.json.
// Run: build-vgicp/benchmarks/flight/relocalize_benchmark [OUT.json]
//   MAVIS_RELOC_TRIALS=100  MAVIS_RELOC_MAPS=survey,mesh  MAVIS_RELOC_FRAMES=3
//   MAVIS_RELOC_SURVEY=DIR (reuse DIR/map.ply if present, else write it there)
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "benchmarks/machine.h"
#include "capture/lidar.h"
#include "capture/survey.h"
#include "core/fs.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/stats.h"
#include "datasets/mesh_sampling.h"
#include "datasets/point_cloud.h"
#include "datasets/site_generator.h"
#include "flight/localization/relocalize.h"

namespace mavis {
namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

std::string Env(const char* name, const std::string& fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::string(v) : fallback;
}

struct Trial {
  Rigid3d truth;                      // world_from_sensor
  Eigen::Vector3d gravity_in_scan;    // with the attitude error
  std::vector<Eigen::Vector3f> scan;  // sensor frame
};

constexpr double kDeg = M_PI / 180.0;
constexpr double kGravityErrorDeg = 0.5;
constexpr double kCorrectM = 0.1, kCorrectDeg = 1.0;

std::vector<Trial> MakeTrials(const Site& site, int count, int frames) {
  LidarOptions lidar_options;
  lidar_options.seed = 7;
  const Lidar lidar(site, lidar_options);
  std::mt19937_64 rng(2024);
  std::uniform_real_distribution<double> ux(0.5, 79.5), uy(0.5, 49.5), uz(1.5, 3.5), uyaw(-M_PI, M_PI),
      utilt(-5 * kDeg, 5 * kDeg), uangle(0, 2 * M_PI);
  std::vector<Trial> trials;
  for (int k = 0; k < count; ++k) {
    Eigen::Vector3d p;
    do {
      p = {ux(rng), uy(rng), uz(rng)};
    } while (lidar.raycaster().Clearance(p, 1.0) < 0.8);
    Trial t;
    const Eigen::Quaterniond q(Eigen::AngleAxisd(uyaw(rng), Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(utilt(rng), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(utilt(rng), Eigen::Vector3d::UnitX()));
    t.truth = Rigid3d(q, p);
    const double a = uangle(rng);  // the attitude error's horizontal axis
    const Eigen::Quaterniond believed =
        q * Eigen::Quaterniond(Eigen::AngleAxisd(kGravityErrorDeg * kDeg, Eigen::Vector3d(std::cos(a), std::sin(a), 0)));
    t.gravity_in_scan = believed.inverse() * Eigen::Vector3d(0, 0, -1);
    const double t0 = 10.0 * k;  // a fresh stretch of the scan pattern per trial
    const Trajectory still({t0, t0 + 10.0}, {t.truth, t.truth});
    for (int f = 0; f < frames; ++f) {
      const LidarFrame frame = lidar.Scan(still, t0 + f / lidar_options.frame_rate);
      t.scan.insert(t.scan.end(), frame.points.begin(), frame.points.end());
    }
    trials.push_back(std::move(t));
  }
  return trials;
}

nlohmann::json RunMap(const std::string& name, const std::vector<Eigen::Vector3f>& map, const std::vector<Trial>& trials,
                      const RelocalizerOptions& options) {
  auto start = Clock::now();
  const Relocalizer relocalizer(map, options);
  const double index_seconds = Seconds(start);
  nlohmann::json out = {{"map", name}, {"map_points", map.size()}, {"structure_cells", relocalizer.num_structure_cells()},
                        {"floor_z", relocalizer.floor_z()}, {"roof_z", relocalizer.roof_z()},
                        {"index_seconds", index_seconds}};
  int correct = 0, rejected = 0, wrong_accepted = 0, rejected_but_right = 0;
  std::vector<double> seconds, match_seconds, errors_m, errors_deg;
  for (std::size_t k = 0; k < trials.size(); ++k) {
    const Trial& t = trials[k];
    const RelocalizationResult r = relocalizer.Relocalize(t.scan, t.gravity_in_scan);
    const double em = (r.map_from_scan.translation - t.truth.translation).norm();
    const double edeg = RotationAngleDeg(r.map_from_scan.rotation, t.truth.rotation);
    const bool right = em < kCorrectM && edeg < kCorrectDeg;
    seconds.push_back(r.seconds);
    match_seconds.push_back(r.match_seconds);
    if (r.accepted && right) {
      ++correct;
      errors_m.push_back(em);
      errors_deg.push_back(edeg);
    }
    if (r.accepted && !right) ++wrong_accepted;
    if (!r.accepted) ++rejected, rejected_but_right += right;
    out["trials"].push_back({{"truth", {t.truth.translation.x(), t.truth.translation.y(), t.truth.translation.z()}},
                             {"scan_points", t.scan.size()}, {"accepted", r.accepted}, {"reason", r.reason},
                             {"error_m", em}, {"error_deg", edeg}, {"fitness", r.fitness},
                             {"second_fitness", r.second_fitness}, {"scan_points_2d", r.scan_points},
                             {"match_score", r.match_score}, {"second_match_score", r.second_match_score},
                             {"yaw_steps", r.yaw_steps}, {"nodes", r.nodes}, {"match_seconds", r.match_seconds},
                             {"seconds", r.seconds}});
    std::printf("%s %3zu: %s %-5s %6.3f m %6.2f deg fitness %.3f / %.3f, score %.3f / %.3f, %4d points, %4d yaws, "
                "%7lld nodes, match %.3f s, %.3f s  %s\n",
                name.c_str(), k, r.accepted ? "accepted" : "rejected", right ? "right" : "wrong", em, edeg, r.fitness,
                r.second_fitness, r.match_score, r.second_match_score, r.scan_points, r.yaw_steps,
                static_cast<long long>(r.nodes), r.match_seconds, r.seconds, r.reason.c_str());
    std::fflush(stdout);
  }
  const double n = static_cast<double>(trials.size());
  out["summary"] = {{"trials", trials.size()},
                    {"correct", correct},
                    {"success_rate", correct / n},
                    {"rejected", rejected},
                    {"rejected_but_right", rejected_but_right},
                    {"wrong_but_accepted", wrong_accepted},
                    {"median_seconds", Quantile(seconds, 0.5)},
                    {"median_match_seconds", Quantile(match_seconds, 0.5)},
                    {"p95_seconds", Quantile(seconds, 0.95)},
                    {"max_seconds", Quantile(seconds, 1.0)},
                    {"correct_median_error_m", Quantile(errors_m, 0.5)},
                    {"correct_max_error_m", Quantile(errors_m, 1.0)},
                    {"correct_median_error_deg", Quantile(errors_deg, 0.5)},
                    {"correct_max_error_deg", Quantile(errors_deg, 1.0)}};
  std::printf("%s map: %d / %zu correct, %d rejected (%d of them right), %d wrong but accepted; "
              "time median %.3f s, p95 %.3f s, max %.3f s; index %.1f s\n",
              name.c_str(), correct, trials.size(), rejected, rejected_but_right, wrong_accepted,
              Quantile(seconds, 0.5), Quantile(seconds, 0.95), Quantile(seconds, 1.0), index_seconds);
  return out;
}

}  // namespace
}  // namespace mavis

int main(int argc, char** argv) {
  using namespace mavis;
  InitLogging({});
  SetNumThreads(2);
  const std::string out_path = argc > 1 ? argv[1] : std::string(MAVIS_SOURCE_DIR) + "/benchmarks/results/relocalize.json";
  const int num_trials = std::stoi(Env("MAVIS_RELOC_TRIALS", "100"));
  const int frames = std::stoi(Env("MAVIS_RELOC_FRAMES", "3"));
  const std::string maps = Env("MAVIS_RELOC_MAPS", "survey,mesh");
  const std::string survey_dir = Env("MAVIS_RELOC_SURVEY", "");
  nlohmann::json result;
  result["machine"] = {{"cpu", CpuModel()},
                       {"cores", std::thread::hardware_concurrency()},
                       {"threads_used", NumThreads()},
                       {"load_average_at_start", LoadAverage()}};
  result["command"] = std::string(argv[0]) + "  (MAVIS_RELOC_TRIALS=" + std::to_string(num_trials) +
                      " MAVIS_RELOC_FRAMES=" + std::to_string(frames) + " MAVIS_RELOC_MAPS=" + maps +
                      (survey_dir.empty() ? std::string() : " MAVIS_RELOC_SURVEY=" + survey_dir) + ")";

  SiteOptions site_options;
  site_options.preset = "paper";
  site_options.texture_size = 64;  // geometry only
  const Site site = GenerateSite(site_options);
  auto start = Clock::now();
  const std::vector<Trial> trials = MakeTrials(site, num_trials, frames);
  result["trials"] = {{"count", num_trials}, {"frames_per_scan", frames}, {"preset", "paper"},
                      {"gravity_error_deg", kGravityErrorDeg}, {"correct_within", {kCorrectM, kCorrectDeg}},
                      {"height_m", {1.5, 3.5}}, {"tilt_deg", 5.0}, {"min_clearance_m", 0.8},
                      {"simulation_seconds", Seconds(start)}};

  const RelocalizerOptions options;

  result["options"] = {{"grid_resolution", options.grid_resolution}, {"grid_sigma", options.grid_sigma},
                       {"structure_height", {options.structure_min_height, options.structure_max_height}},
                       {"horizontal_normal_z", options.horizontal_normal_z},
                       {"min_structure_points", options.min_structure_points}, {"levels", options.levels},
                       {"scan_z", {options.scan_min_z, options.scan_max_z}}, {"max_range", options.max_range},
                       {"max_match_points", options.max_match_points},
                       {"min_score", options.min_score}, {"hypotheses", options.hypotheses},
                       {"distinct_distance", options.distinct_distance}, {"distinct_deg", options.distinct_deg},
                       {"z_step", options.z_step}, {"vgicp_voxel", options.vgicp.voxel_size},
                       {"scan_voxel", options.scan_voxel}, {"fitness_distance", options.fitness_distance},
                       {"min_fitness", options.min_fitness}, {"min_fitness_margin", options.min_fitness_margin},
                       {"min_misfit_ratio", options.min_misfit_ratio}};

  if (maps.find("survey") != std::string::npos) {
    std::vector<Eigen::Vector3f> map;
    const std::filesystem::path cached = survey_dir.empty() ? std::filesystem::path() : std::filesystem::path(survey_dir) / "map.ply";
    if (!cached.empty() && std::filesystem::exists(cached)) {
      map = ReadCloud(cached).points;
    } else {
      const SurveyOptions survey_options;
      start = Clock::now();
      const SurveyResult survey = RunSurvey(site, survey_options);
      result["survey"] = {{"seconds", Seconds(start)}, {"final_drift_m", survey.final_drift}};
      if (!survey_dir.empty()) WriteSurvey(survey_dir, survey, survey_options);
      map = survey.map.points;
    }
    result["maps"].push_back(RunMap("survey", map, trials, options));
  }
  if (maps.find("mesh") != std::string::npos) {
    MeshSamplingOptions sampling;
    sampling.density = 400;
    result["maps"].push_back(RunMap("mesh", SampleSite(site, sampling).points, trials, options));
  }
  result["machine"]["load_average_at_end"] = LoadAverage();
  WriteFileAtomic(out_path, result.dump(2) + "\n");
  std::printf("wrote %s\n", out_path.c_str());
  return 0;
}
