// Stage options from batch-config JSON: defaults patched with what the config gives, unknown
// keys refused (the option structs would silently ignore a misspelt key), then Check().
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "core/error.h"

namespace mavis {

// Throws naming the first key of `given` (at any depth) that `known` lacks: the option
// structs read only the keys they know, so a misspelt option would be silently ignored. Also
// names a value of the wrong kind: an integer option given 2.5 (nlohmann would truncate it),
// a number given "0.5", a flag given 1; null defaults (unset optionals) take anything.
void CheckKnownKeys(const nlohmann::json& given, const nlohmann::json& known, const std::string& where);

// Adds one option given as "KEY=VALUE" (nested keys with dots: csf.cloth_resolution=0.4) to
// `patch`, VALUE read as the kind of the option's default in `known` (number, whole number,
// true/false, text). Throws InputError "WHERE: ..." naming the key for an unknown key, a
// missing '=' or a value of the wrong kind; ranges are the options' Check().
void SetOption(nlohmann::json& patch, const nlohmann::json& known, const std::string& assignment,
               const std::string& where);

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
