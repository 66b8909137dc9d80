#include "pipeline/options.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace mavis {
namespace {

std::string KnownNames(const nlohmann::json& known) {
  std::string names;
  for (const auto& [k, v] : known.items()) names += (names.empty() ? "" : ", ") + k;
  return names;
}

// "" when `given` can stand for an option whose default is `known`, else what it must be.
std::string KindProblem(const nlohmann::json& given, const nlohmann::json& known) {
  if (known.is_null()) return "";
  if (known.is_number_float()) return given.is_number() ? "" : "a number";
  if (known.is_number_integer()) {
    const double v = given.is_number() ? given.get<double>() : std::nan("");
    // nlohmann wraps what does not fit the field, so the range is checked here: signed
    // options are int, unsigned ones (seeds) uint64.
    const bool fits = known.is_number_unsigned() ? v >= 0 && v <= 18446744073709551615.0
                                                 : v >= std::numeric_limits<int>::min() && v <= std::numeric_limits<int>::max();
    if (std::trunc(v) == v && fits) return "";
    return known.is_number_unsigned() ? "a whole number >= 0" : "a whole number in int range";
  }
  if (given.type() == known.type()) return "";
  if (known.is_boolean()) return "true or false";
  if (known.is_string()) return "text";
  if (known.is_array()) return "a list";
  if (known.is_object()) return "an object";
  return std::string("of type ") + known.type_name();
}

}  // namespace

void CheckKnownKeys(const nlohmann::json& given, const nlohmann::json& known, const std::string& where) {
  // An empty object is a map with user-chosen keys, not a struct.
  if (!given.is_object() || !known.is_object() || known.empty()) return;
  for (const auto& [key, value] : given.items()) {
    if (!known.contains(key)) ThrowInput("{}: unknown option '{}' (known: {})", where, key, KnownNames(known));
    const std::string problem = KindProblem(value, known.at(key));
    MAVIS_CHECK_INPUT(problem.empty(), "{}.{} must be {}, got {}", where, key, problem, value.dump());
    CheckKnownKeys(value, known.at(key), where + "." + key);
  }
}

void SetOption(nlohmann::json& patch, const nlohmann::json& known, const std::string& assignment,
               const std::string& where) {
  const std::size_t eq = assignment.find('=');
  MAVIS_CHECK_INPUT(eq != std::string::npos && eq > 0, "{}: '{}' is not KEY=VALUE", where, assignment);
  const std::string key = assignment.substr(0, eq), text = assignment.substr(eq + 1);
  const nlohmann::json* option = &known;
  std::string parent, pointer;  // the keys walked so far: "csf" and "/csf"
  for (std::size_t start = 0; start <= key.size();) {
    const std::size_t dot = std::min(key.find('.', start), key.size());
    const std::string name = key.substr(start, dot - start);
    MAVIS_CHECK_INPUT(option->is_object(), "{}: unknown option '{}' ('{}' has no fields)", where, key, parent);
    MAVIS_CHECK_INPUT(option->contains(name), "{}: unknown option '{}' (known{}: {})", where, key,
                      parent.empty() ? "" : " in " + parent, KnownNames(*option));
    option = &option->at(name);
    parent = key.substr(0, dot);
    pointer += "/" + name;
    start = dot + 1;
  }
  MAVIS_CHECK_INPUT(!option->is_object(), "{}: '{}' is a group of options, set one of: {}", where, key,
                    KnownNames(*option));
  nlohmann::json value = text;
  if (!option->is_string()) {
    // Numbers, true/false and lists are JSON literals.
    value = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
    MAVIS_CHECK_INPUT(!value.is_discarded(), "{}: {}: '{}' is not a number, true/false or JSON value", where, key, text);
  }
  const std::string problem = KindProblem(value, *option);
  MAVIS_CHECK_INPUT(problem.empty(), "{}: {} must be {}, got '{}'", where, key, problem, text);
  // Option names are identifiers, so they need no escaping in the pointer.
  patch[nlohmann::json::json_pointer(pointer)] = std::move(value);
}

}  // namespace mavis
