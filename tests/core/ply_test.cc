#include "core/ply.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

PlyData MakeCloud(PlyData::Format format) {
  PlyData data;
  data.format = format;
  data.comments.push_back("mavis test");
  PlyElement& v = data.Add("vertex");
  v.Set<float>("x", {0.f, 1.5f, -2.25f, 1e-7f});
  v.Set<float>("y", {1.f, 2.f, 3.f, std::numeric_limits<float>::max()});
  v.Set<double>("z", {0.1, 0.2, 1.0 / 3.0, -1e300});
  v.Set<std::uint8_t>("label", {0, 1, 3, 4});
  v.Set<std::int32_t>("instance", {-1, 7, 8, 2147483647});
  PlyElement& f = data.Add("face");
  f.SetList<std::int32_t>("vertex_indices", {{0, 1, 2}, {1, 2, 3, 0}});
  f.Set<std::uint8_t>("label", {1, 3});
  return data;
}

class PlyFormats : public ::testing::TestWithParam<PlyData::Format> {};

TEST_P(PlyFormats, RoundTripIsExact) {
  const fs::path path = fs::temp_directory_path() / "mavis_ply_roundtrip.ply";
  const PlyData data = MakeCloud(GetParam());
  WritePly(path, data);
  const PlyData back = ReadPly(path);
  ASSERT_EQ(back.elements.size(), 2u);
  const PlyElement& v = back.Require("vertex");
  EXPECT_EQ(v.count, 4u);
  EXPECT_EQ(v.Get<float>("x"), data.Require("vertex").Get<float>("x"));
  EXPECT_EQ(v.Get<float>("y"), data.Require("vertex").Get<float>("y"));
  EXPECT_EQ(v.Get<double>("z"), data.Require("vertex").Get<double>("z"));
  EXPECT_EQ(v.Get<int>("instance"), (std::vector<int>{-1, 7, 8, 2147483647}));
  EXPECT_EQ(v.Require("label").type, PlyType::kUInt8);
  const auto faces = back.Require("face").GetList<int>("vertex_indices");
  EXPECT_EQ(faces, (std::vector<std::vector<int>>{{0, 1, 2}, {1, 2, 3, 0}}));
  // Writing what we read gives the same bytes.
  const fs::path again = fs::temp_directory_path() / "mavis_ply_roundtrip2.ply";
  WritePly(again, back);
  EXPECT_EQ(ReadTextFile(path), ReadTextFile(again));
}

INSTANTIATE_TEST_SUITE_P(Ply, PlyFormats,
                         ::testing::Values(PlyData::Format::kAscii, PlyData::Format::kBinaryLittleEndian));

void WriteRaw(const fs::path& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
}

TEST(Ply, TruncatedBinaryIsAnError) {
  const fs::path path = fs::temp_directory_path() / "mavis_ply_trunc.ply";
  WritePly(path, MakeCloud(PlyData::Format::kBinaryLittleEndian));
  std::string bytes = ReadTextFile(path);
  WriteRaw(path, bytes.substr(0, bytes.size() - 7));
  EXPECT_THROW(ReadPly(path), InputError);
}

TEST(Ply, HeaderLyingAboutCountFailsBeforeAllocating) {
  const fs::path path = fs::temp_directory_path() / "mavis_ply_lie.ply";
  std::string body(10 * 12, '\0');
  WriteRaw(path, "ply\nformat binary_little_endian 1.0\nelement vertex 100000000\nproperty float x\n"
                 "property float y\nproperty float z\nend_header\n" + body);
  try {
    ReadPly(path);
    FAIL() << "expected an error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("announces 100000000 rows"), std::string::npos) << e.what();
  }
}

TEST(Ply, MalformedHeaderAndValues) {
  const fs::path path = fs::temp_directory_path() / "mavis_ply_bad.ply";
  WriteRaw(path, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n");
  EXPECT_THROW(ReadPly(path), InputError);
  WriteRaw(path, "ply\nformat ascii 1.0\nelement vertex 1\nproperty quux x\nend_header\n1\n");
  EXPECT_THROW(ReadPly(path), InputError);
  WriteRaw(path, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\nabc\n");
  EXPECT_THROW(ReadPly(path), InputError);
  WriteRaw(path, "PLY?");
  EXPECT_THROW(ReadPly(path), InputError);
}

TEST(Ply, AsciiNanParses) {
  const fs::path path = fs::temp_directory_path() / "mavis_ply_nan.ply";
  WriteRaw(path, "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\nnan\n1\n");
  const auto x = ReadPly(path).Require("vertex").Get<float>("x");
  EXPECT_TRUE(std::isnan(x[0]));
  EXPECT_EQ(x[1], 1.f);
}

}  // namespace
}  // namespace mavis
