#include "pipeline/batch.h"

#include <cmath>
#include <map>
#include <set>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "datasets/json_fields.h"
#include "datasets/point_cloud.h"
#include "datasets/site.h"
#include "flight/mission/plan_stage.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

// Top-level keys of a batch config; each stage key holds that stage's options.
const std::set<std::string> kKeys = {"name", "site", "survey", "segment", "instances", "orbit",
                                     "capture", "plan", "fly", "log", "triage", "refine", "splat"};
// Keys of `log`, the post-flight source: a capture log (e.g. from `mavis import`) and what to
// model in it: the instances of an instances.json, one box, the box of a cloud, or (none of
// these) the whole scene.
const std::set<std::string> kLogKeys = {"path", "instances", "box", "crop", "map", "site"};
const std::set<std::string> kLogPathKeys = {"path", "instances", "crop", "map", "site"};
// Keys of `instances`: which detected instances are modelled, and whether the flight scans only
// those ("selected") or every instance of the plan ("all").
const std::set<std::string> kInstanceKeys = {"classes", "max", "fly"};

std::string Joined(const std::set<std::string>& keys) {
  std::string out;
  for (const auto& k : keys) out += (out.empty() ? "" : ", ") + k;
  return out;
}

struct Selected {
  nlohmann::json instance;  // as the segment stage found it
  int site_instance = -1;   // the site's instance it matches (the orbit flies around it)
};

bool WantedClass(const nlohmann::json& config, const std::string& cls) {
  const auto classes = config["instances"]["classes"].get<std::vector<std::string>>();
  return std::find(classes.begin(), classes.end(), cls) != classes.end();
}

// Post-flight batches: the instances of the given instances.json of the chosen classes.
std::vector<Selected> SelectLogInstances(const nlohmann::json& config, const fs::path& instances_file) {
  const int max = config["instances"]["max"].get<int>();
  std::vector<Selected> out;
  const nlohmann::json file = ReadJsonFile(instances_file);
  MAVIS_CHECK_INPUT(file.contains("instances") && file["instances"].is_array(), "{}: missing array 'instances'",
                    instances_file.string());
  for (const auto& j : file["instances"]) {
    InstanceFromJson(j, instances_file.string());  // checks the fields the later stages read
    if (!WantedClass(config, j.value("class", ""))) continue;
    out.push_back({j, -1});
    if (max > 0 && static_cast<int>(out.size()) >= max) break;
  }
  return out;
}

// One instance (id 0, class other) of an axis-aligned box, in the form the segment stage writes.
nlohmann::json BoxInstance(const Eigen::Vector3d& min, const Eigen::Vector3d& max) {
  const auto vec = [](const Eigen::Vector3d& v) { return nlohmann::json::array({v.x(), v.y(), v.z()}); };
  return {{"id", 0},
          {"class", "other"},
          {"round", false},
          {"centre", vec((min + max) / 2)},
          {"normal", {0.0, 0.0, 1.0}},
          {"yaw", 0.0},
          {"size", vec(max - min)},
          {"bbox_min", vec(min)},
          {"bbox_max", vec(max)}};
}

// A post-flight batch without instances.json: the box given, the box of a cloud, or the whole
// scene (a box the refine stage takes from its triangulated points: "extent": "scene").
std::vector<Selected> LogBoxInstance(const nlohmann::json& log) {
  if (log.contains("box")) {
    const auto b = log["box"].get<std::vector<double>>();
    return {{BoxInstance({b[0], b[1], b[2]}, {b[3], b[4], b[5]}), -1}};
  }
  if (log.contains("crop")) {
    const std::string path = log["crop"].get<std::string>();
    const LabelledCloud cloud = ReadCloud(path);
    MAVIS_CHECK_INPUT(!cloud.points.empty(), "batch config: log.crop '{}' has no points", path);
    Eigen::Vector3f min = cloud.points.front(), max = min;
    for (const Eigen::Vector3f& p : cloud.points) {
      min = min.cwiseMin(p);
      max = max.cwiseMax(p);
    }
    return {{BoxInstance(min.cast<double>(), max.cast<double>()), -1}};
  }
  nlohmann::json scene = BoxInstance(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero());
  scene["extent"] = "scene";
  return {{scene, -1}};
}

// Matches each detected instance to its site instance (MatchSiteInstance): the scripted orbit
// flies around the site's id, and the simulator's instance masks are drawn with it.
std::vector<Selected> SelectInstances(const nlohmann::json& config, const fs::path& segment_dir,
                                      const fs::path& site_dir) {
  const int max = config["instances"]["max"].get<int>();
  const std::vector<SiteInstance> truth = ReadInstancesFile(site_dir / "site.json");
  std::vector<Selected> out;
  const nlohmann::json detected = ReadJsonFile(segment_dir / "instances.json");
  for (const auto& j : detected.at("instances")) {
    const SiteInstance found = InstanceFromJson(j, "instances.json");
    const std::string cls = j.value("class", "");
    if (!WantedClass(config, cls)) continue;
    const SiteInstance* best = MatchSiteInstance(truth, found);
    if (best == nullptr) {
      spdlog::warn("detected {} {} at ({:.1f}, {:.1f}) matches no site instance; not captured", cls, found.id,
                   found.centre.x(), found.centre.y());
      continue;
    }
    out.push_back({j, best->id});
    if (max > 0 && static_cast<int>(out.size()) >= max) break;
  }
  return out;
}

}  // namespace

nlohmann::json DemoConfig() {
  return {{"name", "demo"},
          {"site", {{"preset", "small"}, {"seed", 1}}},
          // The flight explores and scans every instance of the site (4 columns, 6 walls) at
          // 0.5 m/s with one 640 × 480 frame a second (the plan camera at half size); the first
          // column's frames are triaged, refined and modelled.
          {"instances", {{"classes", {"column"}}, {"max", 1}, {"fly", "all"}}},
          {"fly", {{"capture", {{"fps", 1.0}}}}},
          // At most ten matching partners a frame (up to 24 by default) keep the refine stage to a few minutes.
          {"refine", {{"matching", {{"max_pairs_per_image", 10}}}}},
          {"splat", {{"iterations", 2000}, {"downscale", 2}, {"max_gaussians", 100000}}}};
}

nlohmann::json NormalizeBatchConfig(const nlohmann::json& config, const fs::path& config_dir) {
  MAVIS_CHECK_INPUT(config.is_object(), "batch config must be a mapping of stage names to options");
  const std::string known = Joined(kKeys);
  for (const auto& [key, value] : config.items()) {
    MAVIS_CHECK_INPUT(kKeys.count(key), "batch config: unknown key '{}' (known: {})", key, known);
    MAVIS_CHECK_INPUT(key == "name" || value.is_object() || value.is_null(), "batch config: '{}' must be a mapping",
                      key);
  }
  nlohmann::json out = config;
  for (const auto& key : kKeys) {
    if (key != "name" && (!out.contains(key) || out[key].is_null())) out[key] = nlohmann::json::object();
  }
  if (!out.contains("name")) out["name"] = "batch";
  if (out["site"].contains("path")) {
    fs::path p = out["site"]["path"].get<std::string>();
    if (p.is_relative()) p = config_dir / p;
    MAVIS_CHECK_INPUT(fs::is_directory(p), "batch config: site.path '{}' is not a folder", p.string());
    out["site"] = {{"path", fs::absolute(p).lexically_normal().string()}};
  }
  if (!out["log"].empty()) {
    nlohmann::json& log = out["log"];
    for (const auto& [key, value] : log.items()) {
      MAVIS_CHECK_INPUT(kLogKeys.count(key), "batch config: log: unknown key '{}' (known: {})", key,
                        Joined(kLogKeys));
      MAVIS_CHECK_INPUT(!kLogPathKeys.count(key) || value.is_string(), "batch config: log.{} must be a path, got {}",
                        key, value.dump());
    }
    MAVIS_CHECK_INPUT(log.contains("path"), "batch config: log.path is required for a post-flight batch");
    MAVIS_CHECK_INPUT(log.contains("instances") + log.contains("box") + log.contains("crop") <= 1,
                      "batch config: log: give one of instances, box and crop (none: the whole scene)");
    if (log.contains("box")) {
      const nlohmann::json& b = log["box"];
      bool ok = b.is_array() && b.size() == 6;
      for (std::size_t i = 0; ok && i < 6; ++i) ok = b[i].is_number() && std::isfinite(b[i].get<double>());
      for (std::size_t i = 0; ok && i < 3; ++i) ok = b[i].get<double>() < b[i + 3].get<double>();
      MAVIS_CHECK_INPUT(ok, "batch config: log.box must be [xmin, ymin, zmin, xmax, ymax, zmax] with each min < max, got {}",
                        b.dump());
    }
    for (const char* key : {"site", "survey", "segment", "orbit", "capture", "plan", "fly"})
      MAVIS_CHECK_INPUT(out[key].empty(), "batch config: '{}' has no effect with 'log' (the flight is given)", key);
    for (auto& [key, value] : log.items()) {
      if (!kLogPathKeys.count(key)) continue;
      fs::path p = value.get<std::string>();
      if (p.is_relative()) p = config_dir / p;
      MAVIS_CHECK_INPUT(fs::exists(p), "batch config: log.{} '{}' does not exist", key, p.string());
      value = fs::absolute(p).lexically_normal().string();
    }
  }
  // Present at all, even empty: `orbit:` beside `fly:` says the user wants both.
  MAVIS_CHECK_INPUT(!config.contains("fly") || !config.contains("orbit"),
                    "batch config: give 'fly' (autonomous flight) or 'orbit' (scripted capture), not both");
  MAVIS_CHECK_INPUT(!config.contains("fly") || !config.contains("capture"),
                    "batch config: with 'fly', camera options go in fly.capture");
  nlohmann::json& sel = out["instances"];
  for (const auto& [key, value] : sel.items())
    MAVIS_CHECK_INPUT(kInstanceKeys.count(key), "batch config: instances: unknown key '{}' (known: {})", key,
                      Joined(kInstanceKeys));
  if (!sel.contains("classes")) sel["classes"] = {"column", "wall"};
  if (!sel.contains("max")) sel["max"] = 0;
  if (!sel.contains("fly")) sel["fly"] = "selected";
  MAVIS_CHECK_INPUT(sel["fly"] == "selected" || sel["fly"] == "all",
                    "batch config: instances.fly must be 'selected' or 'all', got {}", sel["fly"].dump());
  MAVIS_CHECK_INPUT(sel["fly"] == "selected" || config.contains("fly"),
                    "batch config: instances.fly: all needs the autonomous flight ('fly')");
  MAVIS_CHECK_INPUT(sel["classes"].is_array(), "batch config: instances.classes must be a list such as [column, wall]");
  for (const auto& c : sel["classes"]) {
    MAVIS_CHECK_INPUT(c == "column" || c == "wall", "batch config: instances.classes: '{}' is not column or wall",
                      c.dump());
  }
  MAVIS_CHECK_INPUT(sel["max"].is_number_integer() && sel["max"].get<int>() >= 0,
                    "batch config: instances.max must be a whole number >= 0 (0 = all), got {}", sel["max"].dump());
  return out;
}

namespace {

// What a stage reads: other stages' outputs and user files.
struct Inputs {
  std::map<std::string, std::string> deps;
  std::map<std::string, fs::path> files;
};

// triage<suffix> → refine<suffix> on one capture log (`log`: a "capture" stage or a "log"
// file), refining the poses for `selected`, with the site and map in `occluders`. `triage`:
// the triage stage's options.
void AddTriageAndRefine(const nlohmann::json& config, const nlohmann::json& triage,
                        const std::vector<Selected>& selected, const Inputs& log, const Inputs& occluders,
                        const std::string& suffix, std::vector<StageSpec>* specs) {
  nlohmann::json instances = nlohmann::json::array();
  for (const auto& s : selected) instances.push_back(s.instance);
  specs->push_back({"triage" + suffix, "triage", {{"triage", triage}}, log.deps, log.files});
  StageSpec refine{"refine" + suffix, "refine", {{"refine", config["refine"]}, {"instances", instances}}, log.deps,
                   log.files};
  refine.deps["triage"] = "triage" + suffix;
  refine.deps.insert(occluders.deps.begin(), occluders.deps.end());
  refine.files.insert(occluders.files.begin(), occluders.files.end());
  specs->push_back(refine);
}

// One splat stage per instance on the views of the refine stage `refine_id`.
void AddSplat(const nlohmann::json& config, const Selected& s, const std::string& refine_id, std::vector<StageSpec>* specs) {
  nlohmann::json splat = config["splat"];
  const int downscale = splat.value("downscale", 1);
  splat.erase("downscale");
  specs->push_back({"splat/" + std::to_string(s.instance.at("id").get<int>()),
                    "splat",
                    // The site instance (simulated flights) scores the masked PSNR from the log's
                    // instance images; -1 (post-flight) leaves it to the log's own masks/.
                    {{"splat", splat}, {"instance", s.instance}, {"downscale", downscale}, {"mask_instance", s.site_instance}},
                    {{"refine", refine_id}},
                    {}});
}

}  // namespace

CheckedBatch CheckBatch(const nlohmann::json& config, const fs::path& config_dir) {
  CheckedBatch batch(NormalizeBatchConfig(config, config_dir), config.contains("fly"));
  CheckBatchOptions(batch.config());
  return batch;
}

BatchResult RunBatch(const CheckedBatch& batch, const RunOptions& options, Executor& executor) {
  RegisterBuiltinStages();
  const nlohmann::json& config = batch.config();
  std::vector<StageSpec> specs;
  std::vector<Selected> selected;
  const auto add_report = [&](BatchResult* result) {
    StageSpec report{"report", "report", {}, {}, {}};
    for (const auto& s : specs) report.deps[s.id] = s.id;
    specs.push_back(report);
    result->stages = RunStages(specs, options, executor);
    result->report = result->stages.back().dir / "index.html";
  };
  BatchResult result;

  if (!config["log"].empty()) {
    // A post-flight batch: the flight happened; what to model is given, or is the whole scene.
    const nlohmann::json& log = config["log"];
    if (log.contains("instances")) {
      selected = SelectLogInstances(config, log["instances"].get<std::string>());
      MAVIS_CHECK_INPUT(!selected.empty(), "{}: no instance of the classes {} to model",
                        log["instances"].get<std::string>(), config["instances"]["classes"].dump());
    } else {
      selected = LogBoxInstance(log);
    }
    Inputs occluders;
    for (const char* key : {"map", "site"})
      if (log.contains(key)) occluders.files[key] = log[key].get<std::string>();
    AddTriageAndRefine(config, config["triage"], selected, {{}, {{"log", log["path"].get<std::string>()}}}, occluders,
                       "", &specs);
    for (const auto& s : selected) AddSplat(config, s, "refine", &specs);
    add_report(&result);
    return result;
  }

  // Phase 1: the building and its map, then what the drone would inspect.
  StageSpec site{"site", "site", {}, {}, {}};
  if (config["site"].contains("path")) site.files["site"] = config["site"]["path"].get<std::string>();
  else site.params = {{"site", config["site"]}};
  specs.push_back(site);
  specs.push_back({"survey", "survey", {{"survey", config["survey"]}}, {{"site", "site"}}, {}});
  specs.push_back({"segment", "segment", {{"segment", config["segment"]}}, {{"survey", "survey"}}, {}});
  const auto phase1 = RunStages(specs, options, executor);

  // Phase 2: one flight over the selected instances (`fly`), else a scripted orbit per instance.
  const Inputs simulated{{{"site", "site"}, {"survey", "survey"}}, {}};  // the refine stage's occluders
  const auto dir_of = [&](const std::string& id) {
    return std::find_if(phase1.begin(), phase1.end(), [&](const StageOutcome& o) { return o.id == id; })->dir;
  };
  selected = SelectInstances(config, dir_of("segment"), dir_of("site") / "site");
  MAVIS_CHECK_INPUT(!selected.empty(), "segmentation found no instance of the classes {} to inspect",
                    config["instances"]["classes"].dump());
  if (batch.fly()) {
    // The autonomous flight: one plan and one mission over the selected instances, or over every
    // instance of the plan with only the selected ones' frames triaged, refined and modelled.
    nlohmann::json ids = nlohmann::json::array();
    for (const auto& s : selected) ids.push_back(s.instance.at("id"));
    const bool fly_all = config["instances"]["fly"] == "all";
    nlohmann::json fly = config["fly"];
    fly["instances"] = fly_all ? nlohmann::json::array() : ids;
    nlohmann::json triage = config["triage"];
    if (fly_all) triage["instances"] = ids;
    specs.push_back({"plan", "plan", {{"plan", config["plan"]}}, {{"site", "site"}, {"survey", "survey"}, {"segment", "segment"}}, {}});
    specs.push_back({"fly", "fly", {{"fly", fly}},
                     {{"site", "site"}, {"survey", "survey"}, {"plan", "plan"}}, {}});
    AddTriageAndRefine(config, triage, selected, {{{"capture", "fly"}}, {}}, simulated, "", &specs);
    for (const auto& s : selected) AddSplat(config, s, "refine", &specs);
    add_report(&result);
    return result;
  }
  // Per instance capture → triage → refine → splat; the chains run in parallel.
  for (const auto& s : selected) {
    const std::string n = std::to_string(s.instance.at("id").get<int>());
    nlohmann::json orbit = config["orbit"];
    orbit["instance"] = s.site_instance;
    specs.push_back({"capture/" + n, "capture", {{"orbit", orbit}, {"capture", config["capture"]}}, {{"site", "site"}}, {}});
    AddTriageAndRefine(config, config["triage"], {s}, {{{"capture", "capture/" + n}}, {}}, simulated, "/" + n, &specs);
    AddSplat(config, s, "refine/" + n, &specs);
  }
  add_report(&result);
  return result;
}

}  // namespace mavis
