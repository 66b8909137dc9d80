#include "pipeline/config.h"

#include <charconv>
#include <stdexcept>

#include <yaml-cpp/yaml.h>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {

// [-+]?[0-9]+ and [-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?, by hand: std::regex
// recurses once per character and overflows the stack on a long scalar.
std::size_t Digits(const std::string& s, std::size_t i) {
  while (i < s.size() && s[i] >= '0' && s[i] <= '9') ++i;
  return i;
}
bool IsInt(const std::string& s) {
  const std::size_t start = !s.empty() && (s[0] == '-' || s[0] == '+') ? 1 : 0;
  return s.size() > start && Digits(s, start) == s.size();
}
bool IsFloat(const std::string& s) {
  std::size_t i = !s.empty() && (s[0] == '-' || s[0] == '+') ? 1 : 0;
  const std::size_t int_end = Digits(s, i);
  const bool int_part = int_end > i;
  i = int_end;
  if (i < s.size() && s[i] == '.') {
    const std::size_t frac_end = Digits(s, i + 1);
    if (!int_part && frac_end == i + 1) return false;
    i = frac_end;
  } else if (!int_part) {
    return false;
  }
  if (i < s.size() && (s[i] == 'e' || s[i] == 'E')) {
    std::size_t e = i + 1;
    if (e < s.size() && (s[e] == '-' || s[e] == '+')) ++e;
    const std::size_t exp_end = Digits(s, e);
    if (exp_end == e) return false;
    i = exp_end;
  }
  return i == s.size();
}

nlohmann::json Scalar(const YAML::Node& node) {
  const std::string& s = node.Scalar();
  if (node.Tag() == "!") return s;  // quoted: always a string
  if (s == "null" || s == "~" || s.empty()) return nullptr;
  if (s == "true" || s == "True" || s == "TRUE") return true;
  if (s == "false" || s == "False" || s == "FALSE") return false;
  if (IsInt(s)) {
    long long v = 0;
    const char* begin = s.data() + (s[0] == '+' ? 1 : 0);
    if (std::from_chars(begin, s.data() + s.size(), v).ec == std::errc()) return v;
  }
  if (IsFloat(s)) {
    try {
      return std::stod(s);
    } catch (const std::out_of_range&) {
      throw YAML::ParserException(node.Mark(), "number '" + s.substr(0, 40) + "' is out of range");
    }
  }
  return s;
}

// `budget` counts the values still allowed: aliases let a few lines expand exponentially.
nlohmann::json ToJson(const YAML::Node& node, std::size_t& budget) {
  if (budget == 0) throw YAML::ParserException(node.Mark(), "the config expands to too many values (nested aliases?)");
  --budget;
  switch (node.Type()) {
    case YAML::NodeType::Null:
    case YAML::NodeType::Undefined: return nullptr;
    case YAML::NodeType::Scalar: return Scalar(node);
    case YAML::NodeType::Sequence: {
      nlohmann::json a = nlohmann::json::array();
      for (const auto& item : node) a.push_back(ToJson(item, budget));
      return a;
    }
    case YAML::NodeType::Map: {
      nlohmann::json o = nlohmann::json::object();
      for (const auto& kv : node) o[kv.first.as<std::string>()] = ToJson(kv.second, budget);
      return o;
    }
  }
  return nullptr;
}

}  // namespace

nlohmann::json ParseConfigText(const std::string& text, const std::string& where) {
  nlohmann::json config;
  try {
    std::size_t budget = 16 * text.size() + 1024;  // values; without aliases there are fewer than bytes
    config = ToJson(YAML::Load(text), budget);
  } catch (const YAML::Exception& e) {
    ThrowInput("{}: line {} column {}: {}", where, e.mark.line + 1, e.mark.column + 1, e.msg);
  }
  // Stage keys and messages dump() the config, which throws on strings that are not UTF-8.
  try {
    (void)config.dump();
  } catch (const nlohmann::json::type_error& e) {
    ThrowInput("{}: not UTF-8 text ({})", where, e.what());
  }
  return config;
}

nlohmann::json ReadConfigFile(const std::filesystem::path& path) {
  return ParseConfigText(ReadTextFile(path), path.string());
}

}  // namespace mavis
