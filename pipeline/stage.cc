#include "pipeline/stage.h"

#include <mutex>
#include <set>

#include "core/error.h"
#include "core/hash.h"

namespace mavis {
namespace {
std::mutex g_registry_mutex;
std::map<std::string, StageType>& Registry() {
  static std::map<std::string, StageType> registry;
  return registry;
}
}  // namespace

void RegisterStageType(StageType type) {
  std::lock_guard lock(g_registry_mutex);
  Registry()[type.name] = std::move(type);
}

const StageType& FindStageType(const std::string& name) {
  std::lock_guard lock(g_registry_mutex);
  auto it = Registry().find(name);
  if (it == Registry().end()) {
    std::string known;
    for (const auto& [n, t] : Registry()) known += (known.empty() ? "" : ", ") + n;
    ThrowInput("unknown stage type '{}' (known: {})", name, known);
  }
  return it->second;
}

std::vector<std::string> StageTypeNames() {
  std::lock_guard lock(g_registry_mutex);
  std::vector<std::string> names;
  for (const auto& [n, t] : Registry()) names.push_back(n);
  return names;
}

nlohmann::json StageSpecToJson(const StageSpec& spec) {
  nlohmann::json files = nlohmann::json::object();
  for (const auto& [name, path] : spec.files) files[name] = path.string();
  return {{"id", spec.id}, {"type", spec.type}, {"params", spec.params}, {"deps", spec.deps}, {"files", files}};
}

StageSpec StageSpecFromJson(const nlohmann::json& json) {
  StageSpec spec;
  try {
    spec.id = json.at("id").get<std::string>();
    spec.type = json.at("type").get<std::string>();
    spec.params = json.value("params", nlohmann::json::object());
    spec.deps = json.value("deps", std::map<std::string, std::string>{});
    const nlohmann::json files = json.value("files", nlohmann::json::object());
    for (const auto& [name, path] : files.items()) {
      spec.files[name] = path.get<std::string>();
    }
  } catch (const nlohmann::json::exception& e) {
    ThrowInput("stage spec: {}", e.what());
  }
  return spec;
}

std::vector<StageSpec> TopologicalOrder(const std::vector<StageSpec>& specs) {
  std::map<std::string, const StageSpec*> by_id;
  for (const auto& s : specs) {
    MAVIS_CHECK_INPUT(!s.id.empty(), "stage of type '{}' has an empty id", s.type);
    MAVIS_CHECK_INPUT(by_id.emplace(s.id, &s).second, "stage id '{}' appears twice", s.id);
  }
  std::vector<StageSpec> ordered;
  std::set<std::string> done, visiting;
  std::function<void(const StageSpec&)> visit = [&](const StageSpec& s) {
    if (done.count(s.id)) return;
    MAVIS_CHECK_INPUT(!visiting.count(s.id), "stage '{}' depends on itself through a cycle", s.id);
    visiting.insert(s.id);
    for (const auto& [name, dep] : s.deps) {
      auto it = by_id.find(dep);
      MAVIS_CHECK_INPUT(it != by_id.end(), "stage '{}' input '{}' names unknown stage '{}'", s.id, name, dep);
      visit(*it->second);
    }
    visiting.erase(s.id);
    done.insert(s.id);
    ordered.push_back(s);
  };
  for (const auto& s : specs) visit(s);
  for (auto& s : ordered) {
    if (s.params.is_null()) s.params = nlohmann::json::object();  // {} and null hash alike
  }
  return ordered;
}

StageKeys ComputeKeys(const std::vector<StageSpec>& ordered, const ChooseKey& choose) {
  std::map<std::string, std::string> path_hashes;  // the same folder feeds many stages
  StageKeys keys;
  for (const auto& spec : ordered) {
    const StageType& type = FindStageType(spec.type);
    nlohmann::json files = nlohmann::json::object();
    for (const auto& [name, path] : spec.files) {
      const std::string p = std::filesystem::absolute(path).lexically_normal().string();
      auto it = path_hashes.find(p);
      if (it == path_hashes.end()) it = path_hashes.emplace(p, Sha256OfPath(path)).first;
      files[name] = it->second;
    }
    nlohmann::json dep_inputs = nlohmann::json::object(), dep_keys = nlohmann::json::object();
    for (const auto& [name, id] : spec.deps) {
      dep_inputs[name] = keys.input.at(id);
      dep_keys[name] = keys.key.at(id);
    }
    // nlohmann::json objects are ordered maps, so dump() is canonical.
    const std::string input = Sha256Hex(nlohmann::json{{"type", spec.type},
                                                       {"version", type.version},
                                                       {"params", spec.params},
                                                       {"deps", dep_inputs},
                                                       {"files", files}}
                                            .dump());
    const std::string key =
        Sha256Hex(nlohmann::json{{"input", input}, {"code", type.code}, {"deps", dep_keys}}.dump());
    keys.input[spec.id] = input;
    keys.key[spec.id] = choose ? choose(spec.id, input, key) : key;
  }
  return keys;
}

}  // namespace mavis
