// Stages of a batch: what a stage is (type, parameters, inputs) and how its cache key is made.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace mavis {

// What a running stage sees. It writes its outputs into `out_dir` (a staging folder that
// becomes WORK/<stage>/<key>/ only when the stage returns) and returns its metrics.
struct StageContext {
  std::string stage_id;
  std::filesystem::path out_dir;
  nlohmann::json params;
  std::map<std::string, std::filesystem::path> inputs;  // dependency name -> its output folder
  std::map<std::string, std::filesystem::path> files;   // input name -> user file or folder
};

// Code of one kind of stage. `code` identifies the code that computes its outputs (for the
// built-in stages, CodeIdentity() of the modules it calls), so a changed algorithm is never
// answered from results of the old one; bump `version` when an output's format changes.
struct StageType {
  std::string name;
  int version = 1;
  std::function<nlohmann::json(const StageContext&)> run;
  std::string code;
};

void RegisterStageType(StageType type);
// Throws InputError listing the known types when `name` is unknown.
const StageType& FindStageType(const std::string& name);
std::vector<std::string> StageTypeNames();

// One node of a batch graph.
struct StageSpec {
  std::string id;    // unique in the batch and its folder under WORK, e.g. "segment", "splat/3"
  std::string type;  // a registered StageType
  nlohmann::json params = nlohmann::json::object();
  std::map<std::string, std::string> deps;              // input name -> id of the stage it reads
  std::map<std::string, std::filesystem::path> files;   // input name -> file or folder, content-hashed
};

nlohmann::json StageSpecToJson(const StageSpec& spec);
StageSpec StageSpecFromJson(const nlohmann::json& json);

// Specs sorted so every dependency comes before its users; throws InputError on unknown
// dependencies, duplicate ids or cycles.
std::vector<StageSpec> TopologicalOrder(const std::vector<StageSpec>& specs);

// The two keys of every spec (given in topological order), SHA-256 both. `input` is what was
// asked: the stage type, its version, the canonical parameters, the content hashes of its files
// (each file hashed once) and its dependencies' input keys. `key`, the name of the result's
// folder, adds the stage's code identity and its dependencies' keys, so a code change makes
// stale the stages whose code changed and every stage downstream of them.
struct StageKeys {
  std::map<std::string, std::string> input;
  std::map<std::string, std::string> key;
};
// `choose(id, input_key, key)` may name another key for a stage (a result to reuse; its
// dependents' keys then follow it); by default every stage keeps its own.
using ChooseKey = std::function<std::string(const std::string& id, const std::string& input_key, const std::string& key)>;
StageKeys ComputeKeys(const std::vector<StageSpec>& ordered, const ChooseKey& choose = {});

}  // namespace mavis
