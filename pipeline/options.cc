#include "pipeline/options.h"

namespace mavis {

void CheckKnownKeys(const nlohmann::json& given, const nlohmann::json& known, const std::string& where) {
  // An empty object is a map with user-chosen keys, not a struct.
  if (!given.is_object() || !known.is_object() || known.empty()) return;
  for (const auto& [key, value] : given.items()) {
    if (!known.contains(key)) {
      std::string names;
      for (const auto& [k, v] : known.items()) names += (names.empty() ? "" : ", ") + k;
      ThrowInput("{}: unknown option '{}' (known: {})", where, key, names);
    }
    CheckKnownKeys(value, known.at(key), where + "." + key);
  }
}

}  // namespace mavis
