#include "pipeline/config.h"

#include <charconv>
#include <regex>

#include <yaml-cpp/yaml.h>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {

nlohmann::json Scalar(const YAML::Node& node) {
  const std::string& s = node.Scalar();
  if (node.Tag() == "!") return s;  // quoted: always a string
  static const std::regex kInt(R"([-+]?[0-9]+)");
  static const std::regex kFloat(R"([-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?)");
  if (s == "null" || s == "~" || s.empty()) return nullptr;
  if (s == "true" || s == "True" || s == "TRUE") return true;
  if (s == "false" || s == "False" || s == "FALSE") return false;
  if (std::regex_match(s, kInt)) {
    long long v = 0;
    const char* begin = s.data() + (s[0] == '+' ? 1 : 0);
    if (std::from_chars(begin, s.data() + s.size(), v).ec == std::errc()) return v;
  }
  if (std::regex_match(s, kFloat)) return std::stod(s);
  return s;
}

nlohmann::json ToJson(const YAML::Node& node) {
  switch (node.Type()) {
    case YAML::NodeType::Null:
    case YAML::NodeType::Undefined: return nullptr;
    case YAML::NodeType::Scalar: return Scalar(node);
    case YAML::NodeType::Sequence: {
      nlohmann::json a = nlohmann::json::array();
      for (const auto& item : node) a.push_back(ToJson(item));
      return a;
    }
    case YAML::NodeType::Map: {
      nlohmann::json o = nlohmann::json::object();
      for (const auto& kv : node) o[kv.first.as<std::string>()] = ToJson(kv.second);
      return o;
    }
  }
  return nullptr;
}

}  // namespace

nlohmann::json ParseConfigText(const std::string& text, const std::string& where) {
  try {
    return ToJson(YAML::Load(text));
  } catch (const YAML::Exception& e) {
    ThrowInput("{}: line {} column {}: {}", where, e.mark.line + 1, e.mark.column + 1, e.msg);
  }
}

nlohmann::json ReadConfigFile(const std::filesystem::path& path) {
  return ParseConfigText(ReadTextFile(path), path.string());
}

}  // namespace mavis
