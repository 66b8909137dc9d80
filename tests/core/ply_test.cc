#include "core/ply.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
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

// Found by tests/fuzz (ply): a binary element without properties has rows of zero bytes, so no
// byte count bounded it and 2^31 empty rows looped for seconds.
TEST(Ply, RowsWithoutPropertiesAreBoundedByTheFileSize) {
  const fs::path path = fs::temp_directory_path() / "mavis_ply_empty_rows.ply";
  WriteRaw(path, "ply\nformat binary_little_endian 1.0\nelement nothing 2147483648\nend_header\n" + std::string(100, '\0'));
  try {
    ReadPly(path);
    FAIL() << "expected an error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("announces 2147483648 rows"), std::string::npos) << e.what();
  }
  // As many empty rows as bytes left still read.
  WriteRaw(path, "ply\nformat binary_little_endian 1.0\nelement nothing 3\nend_header\n\n\n\n");
  EXPECT_EQ(ReadPly(path).Require("nothing").count, 3u);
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

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(Ply, GetWholeRefusesFractionsAndValuesOutOfRange) {
  PlyElement v{"vertex", 0, {}};
  v.Set<std::uint16_t>("label", {0, 4, 300});
  v.Set<float>("flabel", {1.0f, 2.7f, 3.0f});
  v.Set<double>("instance", {-1.0, 7.0, 2.5});
  v.Set<std::int32_t>("wide", {-1, 255, 256});
  // Before: 300 became 44 (a label that counts nowhere) and 2.7 became 2.
  EXPECT_EQ(ErrorOf([&] { v.GetWhole<std::uint8_t>("label", "truth.ply"); }),
            "truth.ply: element 'vertex' row 2 property 'label' (ushort): value 300 must be a whole number in 0..255");
  EXPECT_EQ(ErrorOf([&] { v.GetWhole<std::uint8_t>("flabel", "truth.ply"); }),
            "truth.ply: element 'vertex' row 1 property 'flabel' (float): value 2.7 must be a whole number in 0..255");
  EXPECT_EQ(ErrorOf([&] { v.GetWhole<std::int32_t>("instance", "truth.ply"); }),
            "truth.ply: element 'vertex' row 2 property 'instance' (double): value 2.5 must be a whole number in "
            "-2147483648..2147483647");
  EXPECT_THROW(v.GetWhole<std::uint8_t>("wide", "truth.ply"), InputError);  // -1
  // Whole values in range convert whatever the stored type.
  PlyElement ok{"vertex", 0, {}};
  ok.Set<float>("label", {0.f, 4.f, 255.f});
  ok.Set<double>("instance", {-1.0, 2147483647.0, -2147483648.0});
  EXPECT_EQ(ok.GetWhole<std::uint8_t>("label", "x.ply"), (std::vector<std::uint8_t>{0, 4, 255}));
  EXPECT_EQ(ok.GetWhole<std::int32_t>("instance", "x.ply"),
            (std::vector<std::int32_t>{-1, 2147483647, -2147483647 - 1}));
  EXPECT_FALSE(IsWholeIn<std::uint8_t>(std::nan("")));
  EXPECT_FALSE(IsWholeIn<std::int32_t>(std::numeric_limits<double>::infinity()));
}

TEST(Ply, AsciiValueMustFitItsType) {
  // "300" in a uchar column was stored as 44.
  const fs::path path = fs::temp_directory_path() / "mavis_ply_fit.ply";
  WriteRaw(path, "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty uchar label\nend_header\n"
                 "0 4\n1 300\n");
  EXPECT_EQ(ErrorOf([&] { ReadPly(path); }),
            path.string() + ": element 'vertex' row 1 property 'label': value 300 does not fit its type uchar");
  WriteRaw(path, "ply\nformat ascii 1.0\nelement vertex 1\nproperty char c\nend_header\n-129\n");
  EXPECT_THROW(ReadPly(path), InputError);
  WriteRaw(path, "ply\nformat ascii 1.0\nelement vertex 1\nproperty uint c\nend_header\n4294967295\n");
  EXPECT_EQ(ReadPly(path).Require("vertex").Get<double>("c"), std::vector<double>{4294967295.0});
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
