#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"
#include "datasets/site.h"
#include "datasets/site_generator.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

class SiteIo : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / fmt::format("mavis_site_io_{}", ::getpid());
    fs::remove_all(dir_);
    SiteOptions o;
    o.texture_size = 64;
    site_ = GenerateSite(o);
    WriteSite(dir_ / "site", site_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // Copies the written site, lets `edit` break it, and returns ReadSite's message.
  std::string BreakAndRead(const std::function<void(const fs::path&)>& edit) {
    const fs::path broken = dir_ / "broken";
    fs::remove_all(broken);
    fs::copy(dir_ / "site", broken, fs::copy_options::recursive);
    edit(broken);
    try {
      ReadSite(broken);
    } catch (const InputError& e) {
      return e.what();
    }
    return "no error";
  }
  static void Replace(const fs::path& file, const std::string& from, const std::string& to) {
    std::string text = ReadTextFile(file);
    const auto at = text.find(from);
    ASSERT_NE(at, std::string::npos) << from;
    text.replace(at, from.size(), to);
    WriteFileAtomic(file, text);
  }

  fs::path dir_;
  Site site_;
};

TEST_F(SiteIo, RoundTripIsExact) {
  ASSERT_TRUE(fs::exists(dir_ / "site" / "mesh.ply"));
  ASSERT_TRUE(fs::exists(dir_ / "site" / "materials" / "column_01.png"));
  const Site back = ReadSite(dir_ / "site");
  EXPECT_EQ(back.preset, site_.preset);
  EXPECT_EQ(back.seed, site_.seed);
  EXPECT_EQ(back.bounds_min, site_.bounds_min);
  EXPECT_EQ(back.bounds_max, site_.bounds_max);
  EXPECT_EQ(back.mesh.vertices, site_.mesh.vertices);
  EXPECT_EQ(back.mesh.uv, site_.mesh.uv);
  EXPECT_EQ(back.mesh.faces, site_.mesh.faces);
  EXPECT_EQ(back.mesh.face_label, site_.mesh.face_label);
  EXPECT_EQ(back.mesh.face_instance, site_.mesh.face_instance);
  EXPECT_EQ(back.mesh.face_material, site_.mesh.face_material);
  ASSERT_EQ(back.materials.size(), site_.materials.size());
  for (std::size_t i = 0; i < back.materials.size(); ++i) {
    EXPECT_EQ(back.materials[i].name, site_.materials[i].name);
    EXPECT_EQ(back.materials[i].metres_per_texture, site_.materials[i].metres_per_texture);
    EXPECT_EQ(cv::norm(back.materials[i].texture, site_.materials[i].texture, cv::NORM_INF), 0);
  }
  ASSERT_EQ(back.instances.size(), site_.instances.size());
  for (std::size_t i = 0; i < back.instances.size(); ++i) {
    EXPECT_EQ(InstanceToJson(back.instances[i]), InstanceToJson(site_.instances[i]));
  }
}

TEST_F(SiteIo, InstanceJsonRoundTrip) {
  for (const SiteInstance& i : site_.instances) {
    EXPECT_EQ(InstanceToJson(InstanceFromJson(InstanceToJson(i), "test")), InstanceToJson(i));
  }
  nlohmann::json j = InstanceToJson(site_.instances.back());
  j["class"] = "tree";
  EXPECT_THROW(InstanceFromJson(j, "test"), InputError);
  j = InstanceToJson(site_.instances.back());
  j.erase("centre");
  try {
    InstanceFromJson(j, "instances.json: [3]");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("centre"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("instances.json: [3]"), std::string::npos) << e.what();
  }
}

TEST_F(SiteIo, MalformedInputIsAnInputErrorNamingFileAndField) {
  auto expect = [](const std::string& message, const std::string& a, const std::string& b) {
    EXPECT_NE(message.find(a), std::string::npos) << message;
    EXPECT_NE(message.find(b), std::string::npos) << message;
  };
  expect(BreakAndRead([](const fs::path& d) { fs::remove(d / "site.json"); }), "site.json", "cannot open");
  expect(BreakAndRead([](const fs::path& d) { WriteFileAtomic(d / "site.json", "{\"format\": "); }), "site.json",
         "JSON");
  expect(BreakAndRead([](const fs::path& d) { Replace(d / "site.json", "\"preset\"", "\"prest\""); }), "site.json",
         "preset");
  expect(BreakAndRead([](const fs::path& d) { Replace(d / "site.json", "\"class\": \"column\"", "\"class\": 4"); }),
         "instances[", "class");
  expect(BreakAndRead([](const fs::path& d) { Replace(d / "site.json", "materials/floor.png", "../floor.png"); }),
         "materials[", "escapes");
  expect(BreakAndRead([](const fs::path& d) { fs::remove(d / "materials" / "roof.png"); }), "roof.png", "image");
  expect(BreakAndRead([](const fs::path& d) { fs::remove(d / "mesh.ply"); }), "mesh.ply", "cannot open");
  expect(BreakAndRead([](const fs::path& d) { fs::resize_file(d / "mesh.ply", fs::file_size(d / "mesh.ply") / 2); }),
         "mesh.ply", "truncated");
  // Instance ids that site.json does not list, and labels outside 0..4.
  expect(BreakAndRead([](const fs::path& d) { Replace(d / "site.json", "\"id\": 101", "\"id\": 999"); }), "mesh.ply",
         "instance");
  expect(BreakAndRead([](const fs::path& d) { Replace(d / "site.json", "\"id\": 102", "\"id\": 101"); }), "site.json",
         "duplicate");
  expect(BreakAndRead([](const fs::path& d) {
           Replace(d / "site.json", "\"class\": \"column\"", "\"class\": \"wall\"");
         }),
         "mesh.ply", "label");
}

TEST_F(SiteIo, WriteReplacesAnExistingSiteAtomically) {
  SiteOptions o;
  o.texture_size = 64;
  o.seed = 2;
  WriteSite(dir_ / "site", GenerateSite(o));
  EXPECT_EQ(ReadSite(dir_ / "site").seed, 2);
  for (const auto& e : fs::directory_iterator(dir_)) {
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
  }
}

}  // namespace
}  // namespace mavis
