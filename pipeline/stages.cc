// The stage types of a batch: thin wrappers that turn a StageContext into module calls.
#include <filesystem>
#include <mutex>

#include "capture/scripted_capture.h"
#include "capture/survey.h"
#include "core/error.h"
#include "core/fs.h"
#include "datasets/capture_log.h"
#include "datasets/site.h"
#include "datasets/site_generator.h"
#include "flight/mission/fly.h"
#include "flight/mission/plan_stage.h"
#include "flight/perception/segment.h"
#include "pipeline/batch.h"
#include "pipeline/code_identity.h"
#include "pipeline/options.h"
#include "pipeline/report.h"
#include "quality/triage.h"
#include "recon/refine.h"
#include "splatting/data.h"
#include "splatting/trainer.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

template <typename T>
T OptionsFrom(const StageContext& ctx, const std::string& key) {
  return ParseOptions<T>(ctx.params.contains(key) ? &ctx.params.at(key) : nullptr,
                         fmt::format("stage {}: {}", ctx.stage_id, key));
}

// The capture log a stage reads: a user's folder (post-flight batch) or a capture stage's.
fs::path LogDir(const StageContext& ctx) {
  return ctx.files.count("log") ? ctx.files.at("log") : ctx.inputs.at("capture") / "log";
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

nlohmann::json RunCaptureStage(const StageContext& ctx) {
  const OrbitOptions orbit = OptionsFrom<OrbitOptions>(ctx, "orbit");
  CaptureOptions capture = OptionsFrom<CaptureOptions>(ctx, "capture");
  capture.ground_truth = true;
  return CaptureOrbit(ReadSite(SiteDir(ctx)), orbit, capture, ctx.out_dir / "log").ToJson();
}

nlohmann::json RunPlanStage(const StageContext& ctx) {
  return PlanFromFiles(OptionsFrom<PlanOptions>(ctx, "plan"), DefaultPlanCamera(), SiteDir(ctx),
                       ctx.inputs.at("segment") / "instances.json", ctx.inputs.at("survey") / "map.ply", ctx.out_dir);
}

nlohmann::json RunFlyStage(const StageContext& ctx) {
  FlyOptions options = OptionsFrom<FlyOptions>(ctx, "fly");
  options.map = (ctx.inputs.at("survey") / "map.ply").string();
  options.capture.ground_truth = true;
  return RunFly(options, SiteDir(ctx), ctx.inputs.at("plan"), ctx.out_dir / "log");
}

nlohmann::json RunTriageStage(const StageContext& ctx) {
  return RunTriage(OptionsFrom<TriageOptions>(ctx, "triage"), LogDir(ctx), ctx.out_dir);
}

nlohmann::json RunRefineStage(const StageContext& ctx) {
  RefineOptions options = OptionsFrom<RefineOptions>(ctx, "refine");
  // Occluders and initialisation points: the simulated site and survey map, or the user's.
  if (ctx.inputs.count("site")) options.site = SiteDir(ctx);
  if (ctx.files.count("site")) options.site = ctx.files.at("site");
  if (ctx.inputs.count("survey")) options.map = ctx.inputs.at("survey") / "map.ply";
  if (ctx.files.count("map")) options.map = ctx.files.at("map");
  const fs::path keep = ctx.inputs.at("triage") / "keep.txt";
  // RunRefine replaces out_dir when it commits, so its instances input lives beside it.
  const std::string instances_json = nlohmann::json{{"instances", ctx.params.at("instances")}}.dump(2);
  const fs::path instances = TemporarySibling(ctx.out_dir);
  WriteFileAtomic(instances, instances_json);
  nlohmann::json metrics;
  try {
    metrics = RunRefine(options, LogDir(ctx), &keep, &instances, ctx.out_dir);
  } catch (...) {
    fs::remove(instances);
    throw;
  }
  fs::remove(instances);
  WriteFileAtomic(ctx.out_dir / "instances.json", instances_json);
  return metrics;
}

nlohmann::json RunSplatStage(const StageContext& ctx) {
  const std::string id = std::to_string(ctx.params.at("instance").at("id").get<int>());
  const fs::path refine = ctx.inputs.at("refine");
  SplatDataOptions data;
  data.data = refine / "views" / (id + ".json");  // refined poses, train/test split, the log
  if (fs::exists(refine / "points" / (id + ".ply"))) data.points = refine / "points" / (id + ".ply");
  data.cache_dir = ctx.out_dir / "cache";
  data.downscale = ctx.params.value("downscale", 1);
  data.mask_instance = ctx.params.value("mask_instance", -1);
  data.Check();
  const nlohmann::json metrics = TrainSplat(OptionsFrom<SplatOptions>(ctx, "splat"), LoadTrainingData(data), ctx.out_dir);
  // Decoded float images: only worth keeping within the run; the stage output stays small.
  fs::remove_all(data.cache_dir);
  return metrics;
}

}  // namespace

void CheckBatchOptions(const nlohmann::json& config) {
  const auto check = [&]<typename T>(const char* key, T*) {
    ParseOptions<T>(&config.at(key), fmt::format("batch config: {}", key));
  };
  if (!config["site"].contains("path")) check("site", static_cast<SiteOptions*>(nullptr));
  check("survey", static_cast<SurveyOptions*>(nullptr));
  check("segment", static_cast<SegmentOptions*>(nullptr));
  check("orbit", static_cast<OrbitOptions*>(nullptr));
  check("capture", static_cast<CaptureOptions*>(nullptr));
  check("plan", static_cast<PlanOptions*>(nullptr));
  check("fly", static_cast<FlyOptions*>(nullptr));
  check("triage", static_cast<TriageOptions*>(nullptr));
  check("refine", static_cast<RefineOptions*>(nullptr));
  // `downscale` is the batch's own splat key, passed to the data loader.
  nlohmann::json known = SplatOptions{};
  known["downscale"] = 1;
  CheckKnownKeys(config.at("splat"), known, "batch config: splat");
  nlohmann::json splat = config.at("splat");
  splat.erase("downscale");
  ParseOptions<SplatOptions>(&splat, "batch config: splat");
}

void RegisterBuiltinStages() {
  static std::once_flag once;
  std::call_once(once, [] {
    // Each stage's code: the modules it calls (and, through their includes, those below).
    RegisterStageType({"site", 1, RunSiteStage, CodeIdentity({"datasets"})});
    RegisterStageType({"survey", 2, RunSurveyStage, CodeIdentity({"capture"})});
    RegisterStageType({"segment", 3, RunSegmentStage, CodeIdentity({"flight/perception"})});
    RegisterStageType({"capture", 3, RunCaptureStage, CodeIdentity({"capture"})});
    RegisterStageType({"plan", 4, RunPlanStage, CodeIdentity({"flight/mission"})});
    RegisterStageType({"fly", 5, RunFlyStage, CodeIdentity({"flight/mission"})});
    RegisterStageType({"triage", 4, RunTriageStage, CodeIdentity({"quality"})});
    RegisterStageType({"refine", 2, RunRefineStage, CodeIdentity({"recon"})});
    RegisterStageType({"splat", 2, RunSplatStage, CodeIdentity({"splatting"})});
    RegisterStageType({"report", 2, RunReportStage, CodeIdentity({"pipeline/report"})});
  });
}

}  // namespace mavis
