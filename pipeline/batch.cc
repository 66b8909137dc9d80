#include "pipeline/batch.h"

#include <cmath>
#include <set>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "datasets/site.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

// Top-level keys of a batch config; each stage key holds that stage's options.
const std::set<std::string> kKeys = {"name", "site", "survey", "segment", "instances", "orbit",
                                     "capture", "triage", "refine", "splat"};

nlohmann::json ReadJson(const fs::path& path) { return nlohmann::json::parse(ReadTextFile(path)); }

struct Selected {
  nlohmann::json instance;  // as the segment stage found it
  int site_instance = -1;   // the site's instance it matches (the orbit flies around it)
};

// Matches each detected instance to the nearest site instance of the same class: the
// scripted orbit captures need the site's id (the autonomous flight would not).
std::vector<Selected> SelectInstances(const nlohmann::json& config, const fs::path& segment_dir,
                                      const fs::path& site_dir) {
  const nlohmann::json& sel = config["instances"];
  const auto classes = sel["classes"].get<std::vector<std::string>>();
  const int max = sel["max"].get<int>();
  std::vector<SiteInstance> truth;
  const nlohmann::json site = ReadJson(site_dir / "site.json");
  for (const auto& j : site.at("instances")) truth.push_back(InstanceFromJson(j, "site.json"));
  std::vector<Selected> out;
  const nlohmann::json detected = ReadJson(segment_dir / "instances.json");
  for (const auto& j : detected.at("instances")) {
    const SiteInstance found = InstanceFromJson(j, "instances.json");
    const std::string cls = j.value("class", "");
    if (std::find(classes.begin(), classes.end(), cls) == classes.end()) continue;
    const SiteInstance* best = nullptr;
    double best_d = 1.0;  // metres
    for (const auto& t : truth) {
      const double d = (t.centre - found.centre).head<2>().norm();
      if (t.label == found.label && d < best_d) {
        best_d = d;
        best = &t;
      }
    }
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
          {"instances", {{"classes", {"column"}}, {"max", 1}}},
          // One frame a second along a 0.5 m/s orbit: about a minute of flight, tens of frames.
          {"capture", {{"width", 640}, {"height", 480}, {"fps", 1.0}}},
          {"splat", {{"iterations", 1000}, {"downscale", 2}}}};
}

nlohmann::json NormalizeBatchConfig(const nlohmann::json& config, const fs::path& config_dir) {
  MAVIS_CHECK_INPUT(config.is_object(), "batch config must be a mapping of stage names to options");
  std::string known;
  for (const auto& k : kKeys) known += (known.empty() ? "" : ", ") + k;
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
  nlohmann::json& sel = out["instances"];
  if (!sel.contains("classes")) sel["classes"] = {"column", "wall"};
  if (!sel.contains("max")) sel["max"] = 0;
  MAVIS_CHECK_INPUT(sel["classes"].is_array(), "batch config: instances.classes must be a list such as [column, wall]");
  for (const auto& c : sel["classes"]) {
    MAVIS_CHECK_INPUT(c == "column" || c == "wall", "batch config: instances.classes: '{}' is not column or wall",
                      c.dump());
  }
  MAVIS_CHECK_INPUT(sel["max"].is_number_integer() && sel["max"].get<int>() >= 0,
                    "batch config: instances.max must be a whole number >= 0 (0 = all), got {}", sel["max"].dump());
  return out;
}

BatchResult RunBatch(const nlohmann::json& raw_config, const fs::path& config_dir, const RunOptions& options,
                     Executor& executor) {
  RegisterBuiltinStages();
  const nlohmann::json config = NormalizeBatchConfig(raw_config, config_dir);

  // Phase 1: the building and its map, then what the drone would inspect.
  std::vector<StageSpec> specs;
  StageSpec site{"site", "site", {}, {}, {}};
  if (config["site"].contains("path")) site.files["site"] = config["site"]["path"].get<std::string>();
  else site.params = {{"site", config["site"]}};
  specs.push_back(site);
  specs.push_back({"survey", "survey", {{"survey", config["survey"]}}, {{"site", "site"}}, {}});
  specs.push_back({"segment", "segment", {{"segment", config["segment"]}}, {{"survey", "survey"}}, {}});
  const auto phase1 = RunStages(specs, options, executor);

  // Phase 2: per instance, capture → triage → refine → splat; they run in parallel.
  const auto dir_of = [&](const std::string& id) {
    return std::find_if(phase1.begin(), phase1.end(), [&](const StageOutcome& o) { return o.id == id; })->dir;
  };
  const auto selected = SelectInstances(config, dir_of("segment"), dir_of("site") / "site");
  MAVIS_CHECK_INPUT(!selected.empty(), "segmentation found no instance of the classes {} to inspect",
                    config["instances"]["classes"].dump());
  StageSpec report{"report", "report", {}, {}, {}};
  for (const auto& s : specs) report.deps[s.id] = s.id;
  for (const auto& s : selected) {
    const std::string n = std::to_string(s.instance.at("id").get<int>());
    nlohmann::json orbit = config["orbit"];
    orbit["instance"] = s.site_instance;
    specs.push_back({"capture/" + n, "capture", {{"orbit", orbit}, {"capture", config["capture"]}}, {{"site", "site"}}, {}});
    specs.push_back({"triage/" + n, "triage", {{"triage", config["triage"]}}, {{"capture", "capture/" + n}}, {}});
    specs.push_back({"refine/" + n,
                     "refine",
                     {{"refine", config["refine"]}, {"instance", s.instance}},
                     {{"site", "site"}, {"survey", "survey"}, {"capture", "capture/" + n}, {"triage", "triage/" + n}},
                     {}});
    nlohmann::json splat = config["splat"];
    const int downscale = splat.value("downscale", 1);
    splat.erase("downscale");
    specs.push_back({"splat/" + n,
                     "splat",
                     {{"splat", splat}, {"instance", s.instance}, {"downscale", downscale}},
                     {{"refine", "refine/" + n}},
                     {}});
    for (const char* type : {"capture/", "triage/", "refine/", "splat/"}) report.deps[type + n] = type + n;
  }
  specs.push_back(report);
  BatchResult result;
  result.stages = RunStages(specs, options, executor);
  result.report = result.stages.back().dir / "index.html";
  return result;
}

}  // namespace mavis
