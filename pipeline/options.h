// Stage options from batch-config JSON: defaults patched with what the config gives, unknown
// keys refused (the option structs would silently ignore a misspelt key), then Check().
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "core/error.h"

namespace mavis {

// Throws naming the first key of `given` (at any depth) that `known` lacks: the option
// structs read only the keys they know, so a misspelt option would be silently ignored.
void CheckKnownKeys(const nlohmann::json& given, const nlohmann::json& known, const std::string& where);

// Options from their JSON (absent keys: defaults), unknown keys refused, then Check().
template <typename T>
T ParseOptions(const nlohmann::json* json, const std::string& where) {
  T options;
  try {
    if (json != nullptr && !json->is_null()) {
      // Patched onto the defaults rather than parsed alone: a partial nested object (fly:
      // {capture: {fps: 1}}) then keeps the enclosing struct's defaults for that member
      // (FlyOptions' capture has no LiDAR), not the member type's own.
      nlohmann::json merged = options;
      CheckKnownKeys(*json, merged, where);
      merged.merge_patch(*json);
      options = merged.get<T>();
    }
  } catch (const nlohmann::json::exception& e) {
    ThrowInput("{}: {}", where, e.what());
  }
  options.Check();
  return options;
}

}  // namespace mavis
