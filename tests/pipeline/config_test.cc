#include "pipeline/config.h"

#include <gtest/gtest.h>

#include <string>

#include <fmt/format.h>

#include "core/error.h"

namespace mavis {
namespace {

TEST(Config, YamlScalarsBecomeTypedJson) {
  const auto j = ParseConfigText("site:\n  preset: small\n  seed: 3\nsplat: {iterations: 100, lr: 1.5e-3, fast: true}\n"
                                 "name: '42'\nlist: [1, two, null]\n", "test");
  EXPECT_EQ(j["site"]["preset"], "small");
  EXPECT_EQ(j["site"]["seed"], 3);
  EXPECT_DOUBLE_EQ(j["splat"]["lr"].get<double>(), 1.5e-3);
  EXPECT_EQ(j["splat"]["fast"], true);
  EXPECT_EQ(j["name"], "42");
  EXPECT_EQ(j["list"], nlohmann::json::parse(R"([1, "two", null])"));
}

TEST(Config, JsonIsYaml) {
  EXPECT_EQ(ParseConfigText(R"({"a": {"b": [1, 2.5]}})", "test")["a"]["b"][1], 2.5);
}

TEST(Config, SyntaxErrorNamesLine) {
  try {
    ParseConfigText("a: 1\nb: [1, 2\n", "cfg.yaml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cfg.yaml: line"), std::string::npos) << e.what();
  }
}

// Found by tests/fuzz (config) and its harness: each of these escaped as something other than
// InputError (std::out_of_range, a stack overflow in std::regex, nlohmann's type_error) or hung.
std::string ConfigError(const std::string& text) {
  try {
    ParseConfigText(text, "cfg.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "no error";
}

TEST(Config, NumbersOutOfRangeAreInputErrors) {
  EXPECT_NE(ConfigError("a: 1e999\n").find("cfg.yaml: line 1"), std::string::npos) << ConfigError("a: 1e999\n");
  EXPECT_NE(ConfigError("a: [1, -1e-999]\n").find("out of range"), std::string::npos);
  // Integers past 64 bits are still floats, as before.
  EXPECT_DOUBLE_EQ(ParseConfigText("a: 123456789012345678901234567890\n", "t")["a"].get<double>(), 1.2345678901234568e29);
}

TEST(Config, LongScalarsDoNotOverflowTheStack) {
  const auto j = ParseConfigText("a: " + std::string(300000, '7') + "x\nb: 1." + std::string(300000, '5') + "\n", "t");
  EXPECT_EQ(j["a"].get<std::string>().size(), 300001u);
  EXPECT_DOUBLE_EQ(j["b"].get<double>(), 1.5555555555555556);
  // The grammar of the numbers the old regular expressions took.
  const auto k = ParseConfigText("[+1, -2, .5, 1., 1e3, 1E-3, +.5e+2, ., 1e, e3, 1.2.3, 0x10, '7']", "t");
  EXPECT_EQ(k, nlohmann::json::parse(R"([1, -2, 0.5, 1.0, 1000.0, 0.001, 50.0, ".", "1e", "e3", "1.2.3", "0x10", "7"])"));
}

TEST(Config, AliasBombIsRefused) {
  std::string text = "a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n";
  for (int i = 1; i < 9; ++i) {
    text += fmt::format("a{}: &a{} [", i, i);
    for (int k = 0; k < 10; ++k) text += fmt::format("{}*a{}", k ? ", " : "", i - 1);
    text += "]\n";
  }
  EXPECT_NE(ConfigError(text).find("too many values"), std::string::npos) << ConfigError(text);
  // Ordinary reuse of an anchor still works.
  const auto j = ParseConfigText("base: &b {iterations: 10}\none: *b\ntwo: *b\n", "t");
  EXPECT_EQ(j["two"]["iterations"], 10);
}

TEST(Config, TextThatIsNotUtf8IsAnInputError) {
  EXPECT_NE(ConfigError("name: \"\xab\"\n").find("not UTF-8"), std::string::npos) << ConfigError("name: \"\xab\"\n");
}

}  // namespace
}  // namespace mavis
