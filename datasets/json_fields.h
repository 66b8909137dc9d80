// Typed reads of JSON fields whose errors name the file, the object and the key; for both
// nlohmann::json and nlohmann::ordered_json (which keeps key order for byte-stable rewrites).
#pragma once

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {

// Parses a JSON file; a syntax error becomes InputError naming the file and byte offset.
template <typename Json = nlohmann::json>
Json ReadJsonFile(const std::filesystem::path& path) {
  const std::string text = ReadTextFile(path);
  try {
    return Json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    ThrowInput("{}: not valid JSON at byte {} ({})", path.string(), e.byte, e.what());
  } catch (const nlohmann::json::exception& e) {  // e.g. a number out of range
    ThrowInput("{}: not valid JSON ({})", path.string(), e.what());
  }
}

// `where` is how errors name the object, e.g. "transforms.json: frames[3]".
template <typename Json>
const Json& JsonField(const Json& object, const std::string& key, const std::string& where) {
  MAVIS_CHECK_INPUT(object.is_object(), "{}: must be a JSON object, got {}", where, object.type_name());
  auto it = object.find(key);
  MAVIS_CHECK_INPUT(it != object.end(), "{}: missing key '{}'", where, key);
  return *it;
}

// The value as a finite number; `key` only names it in errors.
template <typename Json>
double JsonAsNumber(const Json& v, const std::string& key, const std::string& where) {
  MAVIS_CHECK_INPUT(v.is_number(), "{}: key '{}' must be a number, got {} {}", where, key, v.type_name(), v.dump());
  const double d = v.template get<double>();
  MAVIS_CHECK_INPUT(std::isfinite(d), "{}: key '{}' must be finite, got {}", where, key, d);
  return d;
}

template <typename Json>
double JsonNumber(const Json& object, const std::string& key, const std::string& where) {
  return JsonAsNumber(JsonField(object, key, where), key, where);
}

template <typename Json>
int JsonAsInt(const Json& v, const std::string& key, const std::string& where) {
  MAVIS_CHECK_INPUT(v.is_number_integer(), "{}: key '{}' must be an integer, got {} {}", where, key, v.type_name(),
                    v.dump());
  const auto i = v.template get<long long>();
  MAVIS_CHECK_INPUT(i >= INT32_MIN && i <= INT32_MAX, "{}: key '{}' = {} is out of range", where, key, i);
  return static_cast<int>(i);
}

template <typename Json>
int JsonInt(const Json& object, const std::string& key, const std::string& where) {
  return JsonAsInt(JsonField(object, key, where), key, where);
}

template <typename Json>
std::string JsonString(const Json& object, const std::string& key, const std::string& where) {
  const Json& v = JsonField(object, key, where);
  MAVIS_CHECK_INPUT(v.is_string(), "{}: key '{}' must be a string, got {} {}", where, key, v.type_name(), v.dump());
  return v.template get<std::string>();
}

}  // namespace mavis
