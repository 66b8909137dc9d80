// Batch configuration files: YAML or JSON, read into JSON for canonical hashing.
#pragma once

#include <filesystem>

#include <nlohmann/json.hpp>

namespace mavis {

// Parses YAML (a superset of JSON) into JSON: scalars become integers, numbers, booleans,
// null or strings as YAML 1.2's core schema reads them. Throws InputError with file and line.
nlohmann::json ReadConfigFile(const std::filesystem::path& path);
nlohmann::json ParseConfigText(const std::string& text, const std::string& where);

}  // namespace mavis
