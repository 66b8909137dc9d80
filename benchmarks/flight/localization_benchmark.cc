// End-to-end localisation benchmark: per preset, site → survey (prior map.ply, with its drift) →
// orbit capture log of the first column (IMU, LiDAR, tiny frames) → RunLocalization, from the
// true start and from a 0.3 m / 5° initial error, against the survey map and the mesh-sampled
// site. Writes benchmarks/results/localization.json.
// Run: build/benchmarks/flight/localization_benchmark [OUT.json]  (MAVIS_LOC_PRESETS=small,paper)
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "benchmarks/machine.h"
#include "capture/scripted_capture.h"
#include "capture/survey.h"
#include "core/fs.h"
#include "core/log.h"
#include "core/parallel.h"
#include "datasets/point_cloud.h"
#include "datasets/site.h"
#include "datasets/site_generator.h"
#include "flight/localization/localize.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

double Seconds(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

nlohmann::json Summary(const nlohmann::json& m) {
  nlohmann::json s = {{"registration", m["registration"]}, {"time", m["time"]}};
  for (const char* key : {"body", "cam", "cam_settled"}) {
    if (!m.contains(key)) continue;
    s[key] = nlohmann::json::object();
    for (const char* field : {"ape_rmse", "ape_rmse_aligned", "ape_max", "ape_rot_rmse_deg", "rpe_rmse", "rpe_rot_rmse_deg"}) {
      s[key][field] = m[key][field];
    }
  }
  return s;
}

nlohmann::json RunPreset(const std::string& preset, const fs::path& work) {
  nlohmann::json result = {{"preset", preset}};
  fs::remove_all(work);
  fs::create_directories(work);
  SiteOptions site_options;
  site_options.preset = preset;
  site_options.texture_size = 64;  // the frames are tiny: only IMU and LiDAR matter here
  const Site site = GenerateSite(site_options);
  WriteSite(work / "site", site);

  auto start = std::chrono::steady_clock::now();
  const SurveyOptions survey_options;
  const SurveyResult survey = RunSurvey(site, survey_options);
  WriteSurvey(work / "survey", survey, survey_options);
  result["survey"] = {{"seconds", Seconds(start)},
                      {"map_points", survey.map.size()},
                      {"seconds_flown", survey.seconds_flown},
                      {"final_drift", survey.final_drift}};

  start = std::chrono::steady_clock::now();
  CaptureOptions capture;
  capture.width = 64;
  capture.height = 48;
  capture.subframes = 1;
  capture.noise = false;
  capture.seed = 1;
  OrbitOptions orbit;
  orbit.instance = kFirstColumnInstance;
  const CaptureSummary summary = CaptureOrbit(site, orbit, capture, work / "log");
  result["log"] = summary.ToJson();
  result["log"]["capture_seconds"] = Seconds(start);
  result["log"]["orbit_instance"] = orbit.instance;

  for (const auto& [map_name, map_path] : {std::pair<std::string, fs::path>{"survey", work / "survey" / "map.ply"},
                                           std::pair<std::string, fs::path>{"mesh", work / "site"}}) {
    for (const auto& [error_m, error_deg] : {std::pair<double, double>{0.0, 0.0}, std::pair<double, double>{0.3, 5.0}}) {
      LocalizationOptions options;
      options.init_error_m = error_m;
      options.init_error_deg = error_deg;
      options.seed = 3;
      const std::string name = map_name + (error_m > 0 ? "_init_error" : "_true_start");
      const nlohmann::json m = RunLocalization(options, work / "log", map_path, work / ("localize_" + name));
      nlohmann::json row = Summary(m);
      row["map"] = map_name;
      row["map_planes"] = m["map_planes"];
      row["init_error"] = {error_m, error_deg};
      result["runs"][name] = row;
      std::printf("%s %s: body APE RMSE %.4f m (aligned %.4f m), %.1fx real time per CPU second\n", preset.c_str(),
                  name.c_str(), m["body"]["ape_rmse"].get<double>(), m["body"]["ape_rmse_aligned"].get<double>(),
                  m["time"]["times_real_time_per_cpu"].get<double>());
    }
  }
  return result;
}

}  // namespace
}  // namespace mavis

int main(int argc, char** argv) {
  using namespace mavis;
  InitLogging({});
  const std::string out = argc > 1 ? argv[1] : std::string(MAVIS_SOURCE_DIR) + "/benchmarks/results/localization.json";
  const char* env = std::getenv("MAVIS_LOC_PRESETS");
  std::stringstream presets(env ? env : "small");
  const fs::path work = fs::temp_directory_path() / "mavis_localization_benchmark";
  nlohmann::json result;
  result["machine"] = {{"cpu", CpuModel()},
                       {"cores", std::thread::hardware_concurrency()},
                       {"threads_used", NumThreads()},
                       {"load_average_at_start", LoadAverage()}};
  result["command"] = "build-loc/benchmarks/flight/localization_benchmark  (MAVIS_LOC_PRESETS=small,paper)";
  std::string preset;
  while (std::getline(presets, preset, ',')) result["presets"][preset] = RunPreset(preset, work / preset);
  result["machine"]["load_average_at_end"] = LoadAverage();
  WriteFileAtomic(out, result.dump(2) + "\n");
  std::printf("wrote %s\n", out.c_str());
  return 0;
}
