#include "pipeline/config.h"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace mavis
