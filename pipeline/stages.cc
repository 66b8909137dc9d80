// The stage types of a batch: thin wrappers that turn a StageContext into module calls.
#include <filesystem>
#include <mutex>

#include "capture/scripted_capture.h"
#include "capture/survey.h"
#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "datasets/capture_log.h"
#include "datasets/site.h"
#include "datasets/site_generator.h"
#include "flight/perception/segment.h"
#include "pipeline/batch.h"
#include "pipeline/report.h"
#include "quality/triage.h"
#include "recon/refine.h"
#include "splatting/data.h"
#include "splatting/trainer.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

// Options of a stage from its parameters: defaults for absent keys, then Check().
template <typename T>
T OptionsFrom(const StageContext& ctx, const std::string& key) {
  T options;
  try {
    if (ctx.params.contains(key)) options = ctx.params.at(key).get<T>();
  } catch (const nlohmann::json::exception& e) {
    ThrowInput("stage {}: parameter '{}': {}", ctx.stage_id, key, e.what());
  }
  options.Check();
  return options;
}

fs::path SiteDir(const StageContext& ctx) { return ctx.inputs.at("site") / "site"; }

nlohmann::json RunSiteStage(const StageContext& ctx) {
  Site site = ctx.files.count("site") ? ReadSite(ctx.files.at("site")) : GenerateSite(OptionsFrom<SiteOptions>(ctx, "site"));
  WriteSite(ctx.out_dir / "site", site);
  int columns = 0, walls = 0;
  for (const auto& i : site.instances) {
    columns += i.label == Label::kColumn;
    walls += i.label == Label::kWall;
  }
  return {{"faces", site.mesh.faces.size()}, {"columns", columns}, {"walls", walls}};
}

nlohmann::json RunSurveyStage(const StageContext& ctx) {
  const SurveyOptions options = OptionsFrom<SurveyOptions>(ctx, "survey");
  const SurveyResult result = RunSurvey(ReadSite(SiteDir(ctx)), options);
  WriteSurvey(ctx.out_dir, result, options);
  return {{"map_points", result.map.points.size()},
          {"lidar_points", result.points_simulated},
          {"path_m", result.path_length},
          {"final_drift_m", result.final_drift}};
}

nlohmann::json RunSegmentStage(const StageContext& ctx) {
  // The survey map carries the true label of every point, so it is also the truth.
  const fs::path map = ctx.inputs.at("survey") / "map.ply";
  return RunSegment(OptionsFrom<SegmentOptions>(ctx, "segment"), map, &map, ctx.out_dir);
}

// Writes LOG/masks/<image stem>.png (255 inside `site_instance`) from the simulator's
// ground-truth instance images, for the splat stage's masked PSNR.
void WriteInstanceMasks(const fs::path& log_dir, int site_instance) {
  for (const CaptureFrame& frame : ReadCaptureLog(log_dir).frames) {
    const fs::path ids = log_dir / "gt" / fmt::format("{:06d}_instance.png", frame.id);
    if (!fs::exists(ids)) continue;
    const cv::Mat mask = ReadImage(ids) == site_instance + 1;  // stored as id + 1, 0 = none
    WriteImage(log_dir / "masks" / (FrameImagePath(log_dir, frame).stem().string() + ".png"), mask);
  }
}

nlohmann::json RunCaptureStage(const StageContext& ctx) {
  const OrbitOptions orbit = OptionsFrom<OrbitOptions>(ctx, "orbit");
  CaptureOptions capture = OptionsFrom<CaptureOptions>(ctx, "capture");
  capture.ground_truth = true;
  const fs::path log = ctx.out_dir / "log";
  const nlohmann::json summary = CaptureOrbit(ReadSite(SiteDir(ctx)), orbit, capture, log).ToJson();
  WriteInstanceMasks(log, orbit.instance);
  return summary;
}

nlohmann::json RunTriageStage(const StageContext& ctx) {
  return RunTriage(OptionsFrom<TriageOptions>(ctx, "triage"), ctx.inputs.at("capture") / "log", ctx.out_dir);
}

nlohmann::json RunRefineStage(const StageContext& ctx) {
  RefineOptions options = OptionsFrom<RefineOptions>(ctx, "refine");
  options.site = SiteDir(ctx);
  options.map = ctx.inputs.at("survey") / "map.ply";
  const fs::path keep = ctx.inputs.at("triage") / "keep.txt";
  const fs::path instances = ctx.out_dir / "instance.json";
  WriteFileAtomic(instances, nlohmann::json{{"instances", {ctx.params.at("instance")}}}.dump(2));
  return RunRefine(options, ctx.inputs.at("capture") / "log", &keep, &instances, ctx.out_dir);
}

nlohmann::json RunSplatStage(const StageContext& ctx) {
  const std::string id = std::to_string(ctx.params.at("instance").at("id").get<int>());
  const fs::path refine = ctx.inputs.at("refine");
  SplatDataOptions data;
  data.data = refine / "views" / (id + ".json");  // refined poses, train/test split, the log
  if (fs::exists(refine / "points" / (id + ".ply"))) data.points = refine / "points" / (id + ".ply");
  data.cache_dir = ctx.out_dir / "cache";
  data.downscale = ctx.params.value("downscale", 1);
  data.Check();
  const nlohmann::json metrics = TrainSplat(OptionsFrom<SplatOptions>(ctx, "splat"), LoadTrainingData(data), ctx.out_dir);
  // Decoded float images: only worth keeping within the run; the stage output stays small.
  fs::remove_all(data.cache_dir);
  return metrics;
}

}  // namespace

void RegisterBuiltinStages() {
  static std::once_flag once;
  std::call_once(once, [] {
    RegisterStageType({"site", 1, RunSiteStage});
    RegisterStageType({"survey", 1, RunSurveyStage});
    RegisterStageType({"segment", 1, RunSegmentStage});
    RegisterStageType({"capture", 1, RunCaptureStage});
    RegisterStageType({"triage", 1, RunTriageStage});
    RegisterStageType({"refine", 1, RunRefineStage});
    RegisterStageType({"splat", 1, RunSplatStage});
    RegisterStageType({"report", 1, RunReportStage});
  });
}

}  // namespace mavis
