#include "splatting/gaussians.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/ply.h"
#include "tests/splatting/test_scene.h"

namespace mavis {
namespace {

std::filesystem::path TempPath(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / "mavis_splatting_test";
  std::filesystem::create_directories(dir);
  return dir / name;
}

TEST(GaussiansPly, RoundTripIsBitExact) {
  Gaussians m = testing::RandomGaussians<float>(257, 9);
  m.means[0] = std::numeric_limits<float>::denorm_min();
  m.opacities[3] = -0.0f;
  const auto path = TempPath("round_trip.ply");
  WriteGaussiansPly(path, m);
  const Gaussians r = ReadGaussiansPly(path);
  ASSERT_EQ(r.size(), m.size());
  std::vector<const std::vector<float>*> a, b;
  m.ForEachGroup([&](const std::vector<float>& v, int) { a.push_back(&v); });
  r.ForEachGroup([&](const std::vector<float>& v, int) { b.push_back(&v); });
  for (std::size_t g = 0; g < a.size(); ++g) {
    ASSERT_EQ(a[g]->size(), b[g]->size());
    EXPECT_EQ(std::memcmp(a[g]->data(), b[g]->data(), a[g]->size() * sizeof(float)), 0) << "group " << g;
  }
}

TEST(GaussiansPly, StandardInriaLayout) {
  const Gaussians m = testing::RandomGaussians<float>(3, 2);
  const auto path = TempPath("layout.ply");
  WriteGaussiansPly(path, m);
  const PlyData ply = ReadPly(path);
  EXPECT_EQ(ply.format, PlyData::Format::kBinaryLittleEndian);
  const PlyElement& v = ply.Require("vertex");
  ASSERT_EQ(v.properties.size(), 62u);
  EXPECT_EQ(v.properties[0].name, "x");
  EXPECT_EQ(v.properties[3].name, "nx");
  EXPECT_EQ(v.properties[6].name, "f_dc_0");
  EXPECT_EQ(v.properties[9].name, "f_rest_0");
  EXPECT_EQ(v.properties[53].name, "f_rest_44");
  EXPECT_EQ(v.properties[54].name, "opacity");
  EXPECT_EQ(v.properties[55].name, "scale_0");
  EXPECT_EQ(v.properties[58].name, "rot_0");
  for (const auto& p : v.properties) EXPECT_EQ(p.type, PlyType::kFloat32) << p.name;
  // f_rest is channel-major: f_rest_15 is the green channel's first coefficient.
  EXPECT_EQ(v.Get<float>("f_rest_15")[1], m.sh_rest[45 + 15]);
  EXPECT_EQ(v.Get<float>("rot_0")[2], m.rotations[8]);
}

TEST(GaussiansPly, NanIsAnInputError) {
  Gaussians m = testing::RandomGaussians<float>(4, 3);
  m.log_scales[7] = std::numeric_limits<float>::quiet_NaN();
  const auto path = TempPath("nan.ply");
  WriteGaussiansPly(path, m);
  try {
    ReadGaussiansPly(path);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("scale_1"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("vertex 2"), std::string::npos) << e.what();
  }
}

TEST(GaussiansPly, LowerShDegreeReadsWithZeroRest) {
  PlyData ply;
  PlyElement& v = ply.Add("vertex");
  for (const char* p : {"x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2", "rot_1", "rot_2", "rot_3"}) {
    v.Set<float>(p, {0.5f});
  }
  v.Set<float>("rot_0", {1.0f});
  for (int i = 0; i < 9; ++i) v.Set<float>("f_rest_" + std::to_string(i), {float(i + 1)});
  const auto path = TempPath("degree1.ply");
  WritePly(path, ply);
  const Gaussians m = ReadGaussiansPly(path);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m.sh_rest[0], 1.0f);
  EXPECT_EQ(m.sh_rest[15], 4.0f);  // green starts at f_rest_3 for degree 1
  EXPECT_EQ(m.sh_rest[3], 0.0f);
}

}  // namespace
}  // namespace mavis
