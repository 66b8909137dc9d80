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

// Code of one kind of stage. Bump `version` whenever its outputs would change for the same
// inputs: the version is part of the cache key.
struct StageType {
  std::string name;
  int version = 1;
  std::function<nlohmann::json(const StageContext&)> run;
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

// Cache keys of every spec (given in topological order): SHA-256 of the stage type, its
// version, the canonical parameters, the keys of its dependencies and the content hashes of
// its files (each file hashed once).
std::map<std::string, std::string> ComputeKeys(const std::vector<StageSpec>& ordered);

}  // namespace mavis
