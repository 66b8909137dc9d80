// Batch configs: defaults, the post-flight `log` source, and option typos caught before any work.
#include "pipeline/batch.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/error.h"
#include "flight/mission/fly.h"
#include "pipeline/options.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

std::string ErrorOf(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

class BatchConfig : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("mavis_batch_test_" + std::to_string(::getpid()));
    fs::create_directories(dir_ / "flight");
    std::ofstream(dir_ / "instances.json") << R"({"instances": []})";
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(BatchConfig, FillsDefaults) {
  const auto c = NormalizeBatchConfig(nlohmann::json::object(), dir_);
  EXPECT_EQ(c["name"], "batch");
  EXPECT_EQ(c["instances"]["classes"], nlohmann::json({"column", "wall"}));
  EXPECT_EQ(c["instances"]["max"], 0);
  EXPECT_TRUE(c["log"].empty());
  EXPECT_NO_THROW(CheckBatchOptions(c));
}

TEST_F(BatchConfig, LogPathsResolveAgainstTheConfigFolder) {
  const auto c = NormalizeBatchConfig({{"log", {{"path", "flight"}, {"instances", "instances.json"}}}}, dir_);
  EXPECT_EQ(fs::path(c["log"]["path"].get<std::string>()), (dir_ / "flight").lexically_normal());
  EXPECT_EQ(fs::path(c["log"]["instances"].get<std::string>()), (dir_ / "instances.json").lexically_normal());
}

TEST_F(BatchConfig, LogErrorsNameTheKey) {
  EXPECT_NE(ErrorOf([&] { NormalizeBatchConfig({{"log", {{"instances", "instances.json"}}}}, dir_); }).find("log.path is required"),
            std::string::npos);
  // Without instances the whole scene is modelled; a box must be one.
  EXPECT_NO_THROW(NormalizeBatchConfig({{"log", {{"path", "flight"}}}}, dir_));
  EXPECT_NO_THROW(NormalizeBatchConfig({{"log", {{"path", "flight"}, {"box", {-1, -1, 0, 1, 1, 2}}}}}, dir_));
  EXPECT_NE(ErrorOf([&] { NormalizeBatchConfig({{"log", {{"path", "flight"}, {"box", {-1, -1, 0, 1, -2, 2}}}}}, dir_); })
                .find("log.box must be [xmin, ymin, zmin, xmax, ymax, zmax] with each min < max"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] {
              NormalizeBatchConfig({{"log", {{"path", "flight"}, {"box", {0, 0, 0, 1, 1, 1}}, {"instances", "instances.json"}}}},
                                   dir_);
            }).find("give one of instances, box and crop"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { NormalizeBatchConfig({{"log", {{"path", "nowhere"}, {"instances", "instances.json"}}}}, dir_); })
                .find("log.path"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] {
              NormalizeBatchConfig({{"log", {{"path", "flight"}, {"instances", "instances.json"}, {"mpa", "x"}}}}, dir_);
            }).find("unknown key 'mpa'"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] {
              NormalizeBatchConfig(
                  {{"log", {{"path", "flight"}, {"instances", "instances.json"}}}, {"site", {{"preset", "small"}}}}, dir_);
            }).find("'site' has no effect"),
            std::string::npos);
}

TEST_F(BatchConfig, FlyExcludesTheScriptedOrbit) {
  EXPECT_NE(ErrorOf([&] { NormalizeBatchConfig({{"fly", nullptr}, {"orbit", {{"distance", 2.0}}}}, dir_); })
                .find("not both"),
            std::string::npos);
  // An empty or null `orbit:` beside `fly:` is still both (it used to fly and ignore the orbit).
  EXPECT_NE(ErrorOf([&] { NormalizeBatchConfig({{"fly", {{"scan_speed", 0.4}}}, {"orbit", nlohmann::json::object()}}, dir_); })
                .find("not both"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { NormalizeBatchConfig({{"fly", nullptr}, {"orbit", nullptr}}, dir_); }).find("not both"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { NormalizeBatchConfig({{"fly", nullptr}, {"capture", {{"fps", 2.0}}}}, dir_); })
                .find("fly.capture"),
            std::string::npos);
  EXPECT_EQ(ErrorOf([&] { CheckBatch(DemoConfig(), dir_); }), "");
}

// The normalized config has every key, so CheckBatch keeps whether `fly` was given at all: a
// bare `fly:` is the autonomous flight with default options.
TEST_F(BatchConfig, CheckedBatchKnowsWhetherTheConfigFlies) {
  EXPECT_TRUE(CheckBatch(DemoConfig(), dir_).fly());
  EXPECT_TRUE(CheckBatch({{"fly", nullptr}}, dir_).fly());
  EXPECT_FALSE(CheckBatch(nlohmann::json::object(), dir_).fly());
  EXPECT_FALSE(CheckBatch({{"orbit", {{"distance", 2.0}}}}, dir_).fly());
  EXPECT_TRUE(CheckBatch(nlohmann::json::object(), dir_).config()["fly"].empty());
}

TEST_F(BatchConfig, InstancesFlyIsSelectedOrAllAndNeedsTheFlight) {
  EXPECT_EQ(NormalizeBatchConfig(nlohmann::json::object(), dir_)["instances"]["fly"], "selected");
  EXPECT_EQ(NormalizeBatchConfig(DemoConfig(), dir_)["instances"]["fly"], "all");
  EXPECT_NE(ErrorOf([&] { NormalizeBatchConfig({{"fly", nullptr}, {"instances", {{"fly", "every"}}}}, dir_); })
                .find("instances.fly must be 'selected' or 'all', got \"every\""),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { NormalizeBatchConfig({{"instances", {{"fly", "all"}}}}, dir_); }).find("needs the autonomous flight"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { NormalizeBatchConfig({{"instances", {{"clases", {"wall"}}}}}, dir_); })
                .find("instances: unknown key 'clases'"),
            std::string::npos);
}

TEST(StageOptions, PartialNestedOptionsKeepTheEnclosingDefaults) {
  const nlohmann::json given = {{"capture", {{"fps", 1.0}}}, {"scan_speed", 0.4}};
  const FlyOptions fly = ParseOptions<FlyOptions>(&given, "test");
  EXPECT_DOUBLE_EQ(fly.capture.fps, 1.0);
  EXPECT_DOUBLE_EQ(fly.scan_speed, 0.4);
  EXPECT_FALSE(fly.capture.lidar);  // FlyOptions::DefaultCapture(), not CaptureOptions{}
  EXPECT_EQ(fly.capture.width, FlyOptions::DefaultCapture().width);
  EXPECT_EQ(fly.capture.subframes, FlyOptions::DefaultCapture().subframes);
}

TEST_F(BatchConfig, OptionValuesOfTheWrongKindNameTheirKey) {
  const auto check = [&](const nlohmann::json& config) {
    return ErrorOf([&] { CheckBatch(config, dir_); });
  };
  // nlohmann would truncate 2.5 to 2 and wrap 2^32 + 2 to 2; both are refused.
  EXPECT_NE(check({{"segment", {{"csf", {{"rigidness", 2.5}}}}}}).find("segment.csf.rigidness must be a whole number"),
            std::string::npos);
  EXPECT_NE(check({{"segment", {{"csf", {{"rigidness", 4294967298LL}}}}}}).find("segment.csf.rigidness must be a whole number"),
            std::string::npos);
  EXPECT_NE(check({{"segment", {{"roof_band", "0.3"}}}}).find("segment.roof_band must be a number, got \"0.3\""),
            std::string::npos);
  EXPECT_NE(check({{"segment", {{"csf", {{"slope_smoothing", 1}}}}}}).find("segment.csf.slope_smoothing must be true or false"),
            std::string::npos);
  EXPECT_NE(check({{"segment", {{"csf", 0.5}}}}).find("segment.csf must be an object"), std::string::npos);
  EXPECT_EQ(check({{"segment", {{"roof_band", 1}, {"csf", {{"rigidness", 2.0}}}}}}), "");  // 1 for 1.0, 2.0 for 2
}

TEST(StageOptions, SetOptionTypesTheValueAfterTheDefault) {
  const nlohmann::json known = {{"a", 1.5}, {"n", 3}, {"flag", true}, {"name", "x"}, {"group", {{"b", 0.5}}}};
  nlohmann::json patch = nlohmann::json::object();
  SetOption(patch, known, "a=2", "--set");
  SetOption(patch, known, "group.b=0.25", "--set");
  SetOption(patch, known, "flag=false", "--set");
  SetOption(patch, known, "name=1e3", "--set");  // text options take the text as it is
  SetOption(patch, known, "n=-4", "--set");
  EXPECT_EQ(patch, nlohmann::json({{"a", 2}, {"group", {{"b", 0.25}}}, {"flag", false}, {"name", "1e3"}, {"n", -4}}));
  const auto error = [&](const std::string& assignment) {
    return ErrorOf([&] { SetOption(patch, known, assignment, "--set"); });
  };
  EXPECT_EQ(error("c=1"), "--set: unknown option 'c' (known: a, flag, group, n, name)");
  EXPECT_EQ(error("group.c=1"), "--set: unknown option 'group.c' (known in group: b)");
  EXPECT_EQ(error("a.b=1"), "--set: unknown option 'a.b' ('a' has no fields)");
  EXPECT_EQ(error("group=1"), "--set: 'group' is a group of options, set one of: b");
  EXPECT_EQ(error("a"), "--set: 'a' is not KEY=VALUE");
  EXPECT_EQ(error("=1"), "--set: '=1' is not KEY=VALUE");
  EXPECT_EQ(error("a=x"), "--set: a: 'x' is not a number, true/false or JSON value");
  EXPECT_EQ(error("a="), "--set: a: '' is not a number, true/false or JSON value");
  EXPECT_EQ(error("n=1.5"), "--set: n must be a whole number in int range, got '1.5'");
  EXPECT_EQ(error("flag=1"), "--set: flag must be true or false, got '1'");
  nlohmann::json fresh = nlohmann::json::object();  // a failed assignment leaves the patch as it was
  EXPECT_NE(ErrorOf([&] { SetOption(fresh, known, "group.b=x", "--set"); }), "");
  EXPECT_EQ(fresh, nlohmann::json::object());
}

TEST_F(BatchConfig, OptionTyposStopTheBatchBeforeAnyWork) {
  const auto check = [&](const nlohmann::json& config) {
    return ErrorOf([&] { CheckBatch(config, dir_); });
  };
  EXPECT_NE(check({{"splat", {{"iteratons", 5}}}}).find("splat: unknown option 'iteratons'"), std::string::npos);
  EXPECT_NE(check({{"refine", {{"features", {{"max_featurs", 5}}}}}}).find("refine.features: unknown option 'max_featurs'"),
            std::string::npos);
  EXPECT_EQ(check({{"splat", {{"iterations", 5}, {"downscale", 2}}}}), "");
  EXPECT_NE(check({{"orbit", {{"speed", -1.0}}}}).find("speed"), std::string::npos);
  EXPECT_NE(check({{"fly", {{"capture", {{"fsp", 2.0}}}}}}).find("fly.capture: unknown option 'fsp'"), std::string::npos);
  EXPECT_NE(check({{"plan", {{"scan", {{"gsd", 2.0}}}}}}).find("plan.scan: unknown option 'gsd'"), std::string::npos);
}

}  // namespace
}  // namespace mavis
