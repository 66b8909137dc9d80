#include "datasets/point_cloud.h"

#include <cstring>
#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/ply.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

LabelledCloud RandomCloud(std::size_t n, bool labels, bool instances) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-50.f, 50.f);
  LabelledCloud cloud;
  for (std::size_t i = 0; i < n; ++i) {
    cloud.points.emplace_back(u(rng), u(rng), u(rng) * 1e-3f);
    if (labels) cloud.label.push_back(static_cast<std::uint8_t>(i % 5));
    if (instances) cloud.instance.push_back(static_cast<std::int32_t>(i % 7) - 1);
  }
  return cloud;
}

std::string ErrorOf(const fs::path& path) {
  try {
    ReadCloud(path);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

struct CloudCase {
  const char* ext;
  bool binary, labels, instances;
};

class CloudRoundTrip : public testing::TestWithParam<CloudCase> {};

TEST_P(CloudRoundTrip, IsExactAndByteStable) {
  const CloudCase& c = GetParam();
  const fs::path path = fs::path(testing::TempDir()) / (std::string("cloud_rt") + c.ext);
  const fs::path again = fs::path(testing::TempDir()) / (std::string("cloud_rt2") + c.ext);
  const LabelledCloud cloud = RandomCloud(257, c.labels, c.instances);
  WriteCloud(path, cloud, {c.binary});
  const LabelledCloud back = ReadCloud(path);
  EXPECT_EQ(back.points, cloud.points);
  EXPECT_EQ(back.label, cloud.label);
  EXPECT_EQ(back.instance, cloud.instance);
  WriteCloud(again, back, {c.binary});
  EXPECT_EQ(ReadTextFile(path), ReadTextFile(again));
  fs::remove(path);
  fs::remove(again);
}

INSTANTIATE_TEST_SUITE_P(Formats, CloudRoundTrip,
                         testing::Values(CloudCase{".ply", true, true, true}, CloudCase{".ply", false, true, true},
                                         CloudCase{".ply", true, false, false}, CloudCase{".pcd", true, true, true},
                                         CloudCase{".pcd", false, true, true}, CloudCase{".pcd", false, false, true},
                                         CloudCase{".PCD", true, false, false}));

TEST(Cloud, ReadsPclStyleAsciiWithExtraFieldsAndNan) {
  const fs::path path = fs::path(testing::TempDir()) / "cloud_pcl.pcd";
  WriteFileAtomic(path,
                  "# .PCD v0.7 - Point Cloud Data file format\nVERSION .7\nFIELDS x y z rgb normal label\n"
                  "SIZE 4 4 4 4 4 2\nTYPE F F F F F U\nCOUNT 1 1 1 1 3 1\nWIDTH 2\nHEIGHT 1\n"
                  "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n"
                  "1 2 3 4.2e6 0 0 1 3\n-nan nan 0.5 0 1 0 0 4\n");
  const LabelledCloud cloud = ReadCloud(path);
  ASSERT_EQ(cloud.size(), 2u);
  EXPECT_EQ(cloud.points[0], Eigen::Vector3f(1, 2, 3));
  EXPECT_TRUE(std::isnan(cloud.points[1].x()));
  EXPECT_EQ(cloud.points[1].z(), 0.5f);
  EXPECT_EQ(cloud.label, (std::vector<std::uint8_t>{3, 4}));
  EXPECT_FALSE(cloud.has_instances());
  fs::remove(path);
}

TEST(Cloud, ReadsBinaryCompressed) {
  // Two points, fields x y z label(U1): field-major 2*(4+4+4+1) = 26 bytes. Encoded as one
  // literal run of the x, y values, a back reference repeating them as z, then a literal label run.
  const float x[2] = {1.5f, -2.f}, y[2] = {0.25f, 8.f};
  std::string raw(16, '\0');
  std::memcpy(raw.data(), x, 8);
  std::memcpy(raw.data() + 8, y, 8);
  std::string lzf;
  lzf += static_cast<char>(15);  // literal of 16 bytes
  lzf += raw;
  // Back reference of length 8 (ctrl len field 6 -> 6 + 2) starting 8 bytes back: copies y as z.
  lzf += static_cast<char>((6 << 5) | 0);
  lzf += static_cast<char>(7);  // offset - 1
  lzf += static_cast<char>(1);  // literal of 2 bytes
  lzf += std::string("\x02\x04", 2);
  std::string file =
      "VERSION 0.7\nFIELDS x y z label\nSIZE 4 4 4 1\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\n"
      "POINTS 2\nDATA binary_compressed\n";
  const std::uint32_t sizes[2] = {static_cast<std::uint32_t>(lzf.size()), 26};
  file.append(reinterpret_cast<const char*>(sizes), 8);
  file += lzf;
  const fs::path path = fs::path(testing::TempDir()) / "cloud_lzf.pcd";
  WriteFileAtomic(path, file);
  const LabelledCloud cloud = ReadCloud(path);
  ASSERT_EQ(cloud.size(), 2u);
  EXPECT_EQ(cloud.points[0], Eigen::Vector3f(1.5f, 0.25f, 0.25f));
  EXPECT_EQ(cloud.points[1], Eigen::Vector3f(-2.f, 8.f, 8.f));
  EXPECT_EQ(cloud.label, (std::vector<std::uint8_t>{2, 4}));
  // A corrupt back reference is an error, not a read out of bounds.
  file[file.size() - 4] = static_cast<char>(200);  // offset beyond what was written
  WriteFileAtomic(path, file);
  EXPECT_NE(ErrorOf(path).find("corrupt binary_compressed data"), std::string::npos) << ErrorOf(path);
  fs::remove(path);
}

// Found by tests/fuzz (point_cloud): WIDTH x HEIGHT overflowed (signed, undefined), and a
// binary_compressed header's POINTS was allocated before the compressed sizes were looked at.
TEST(Cloud, HugeCountsFailBeforeAllocating) {
  const fs::path path = fs::path(testing::TempDir()) / "cloud_huge.pcd";
  WriteFileAtomic(path, "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 4611686018427387904\nHEIGHT 4\nDATA ascii\n1 2 3\n");
  EXPECT_NE(ErrorOf(path).find("too large"), std::string::npos) << ErrorOf(path);
  std::string file = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1000000000\nDATA binary_compressed\n";
  const std::uint32_t sizes[2] = {2, 12};
  file.append(reinterpret_cast<const char*>(sizes), 8);
  file += std::string("\x00\x01", 2);
  WriteFileAtomic(path, file);
  EXPECT_NE(ErrorOf(path).find("cannot hold them"), std::string::npos) << ErrorOf(path);
  fs::remove(path);
}

TEST(Cloud, MalformedInputsGiveOneClearError) {
  const fs::path dir = fs::path(testing::TempDir()) / "cloud_bad";
  fs::create_directories(dir);
  const LabelledCloud cloud = RandomCloud(10, true, true);
  WriteCloud(dir / "ok.pcd", cloud);
  std::string binary = ReadTextFile(dir / "ok.pcd");
  WriteFileAtomic(dir / "truncated.pcd", binary.substr(0, binary.size() - 5));
  EXPECT_NE(ErrorOf(dir / "truncated.pcd").find("truncated: header says 10 points"), std::string::npos)
      << ErrorOf(dir / "truncated.pcd");
  WriteCloud(dir / "ok_ascii.pcd", cloud, {false});
  std::string ascii = ReadTextFile(dir / "ok_ascii.pcd");
  WriteFileAtomic(dir / "truncated_ascii.pcd", ascii.substr(0, ascii.size() - 30));
  EXPECT_NE(ErrorOf(dir / "truncated_ascii.pcd").find("truncated: point 9 of 10"), std::string::npos)
      << ErrorOf(dir / "truncated_ascii.pcd");
  WriteFileAtomic(dir / "noz.pcd", "FIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 0\nDATA ascii\n");
  EXPECT_NE(ErrorOf(dir / "noz.pcd").find("PCD has no field 'z'"), std::string::npos);
  WriteFileAtomic(dir / "arity.pcd", "FIELDS x y z\nSIZE 4 4\nDATA ascii\n");
  EXPECT_NE(ErrorOf(dir / "arity.pcd").find("arity.pcd:2: SIZE has 2 entries, FIELDS has 3"), std::string::npos);
  WriteFileAtomic(dir / "nodata.pcd", "FIELDS x y z\n");
  EXPECT_NE(ErrorOf(dir / "nodata.pcd").find("without a DATA line"), std::string::npos);
  WriteFileAtomic(dir / "word.pcd", "FIELDS x y z\nPOINTS 1\nDATA ascii\n1 2 zz\n");
  EXPECT_NE(ErrorOf(dir / "word.pcd").find("point 0: 'zz' is not a number"), std::string::npos) << ErrorOf(dir / "word.pcd");
  WriteCloud(dir / "ok.ply", cloud);
  std::string ply = ReadTextFile(dir / "ok.ply");
  WriteFileAtomic(dir / "truncated.ply", ply.substr(0, ply.size() - 3));
  EXPECT_NE(ErrorOf(dir / "truncated.ply").find("truncated.ply"), std::string::npos);
  EXPECT_NE(ErrorOf(dir / "cloud.xyz").find("unknown point cloud extension '.xyz'"), std::string::npos);
  LabelledCloud bad = cloud;
  bad.label.pop_back();
  EXPECT_THROW(WriteCloud(dir / "bad.ply", bad), InputError);
  EXPECT_FALSE(fs::exists(dir / "bad.ply"));
  fs::remove_all(dir);
}

// DESIGN.md: label is uint8, instance int32. A file may store them wider or as floats, but a value
// that does not convert exactly (300 became 44 and vanished from the scores, 2.7 became 2) is refused.
TEST(Cloud, LabelsAndInstancesMustBeWholeAndInRange) {
  const fs::path dir = fs::path(testing::TempDir()) / "cloud_labels";
  fs::create_directories(dir);
  auto write_ply = [&](const std::string& name, auto label, auto instance) {
    PlyData ply;
    PlyElement& v = ply.Add("vertex");
    v.Set<float>("x", {0.f, 1.f, 2.f});
    v.Set<float>("y", {0.f, 0.f, 0.f});
    v.Set<float>("z", {0.f, 0.f, 0.f});
    v.Set("label", label);
    v.Set("instance", instance);
    WritePly(dir / name, ply);
    return dir / name;
  };
  const fs::path wide =
      write_ply("wide.ply", std::vector<std::uint16_t>{1, 300, 2}, std::vector<std::int32_t>{0, 1, 2});
  EXPECT_EQ(ErrorOf(wide), wide.string() + ": element 'vertex' row 1 property 'label' (ushort): value 300 must be a "
                                           "whole number in 0..255");
  const fs::path frac = write_ply("frac.ply", std::vector<float>{1.f, 2.f, 2.7f}, std::vector<std::int32_t>{0, 1, 2});
  EXPECT_EQ(ErrorOf(frac), frac.string() + ": element 'vertex' row 2 property 'label' (float): value 2.7 must be a "
                                           "whole number in 0..255");
  const fs::path inst = write_ply("inst.ply", std::vector<std::uint8_t>{1, 2, 3}, std::vector<float>{-1.f, 0.5f, 1.f});
  EXPECT_NE(ErrorOf(inst).find("row 1 property 'instance' (float): value 0.5 must be a whole number"),
            std::string::npos)
      << ErrorOf(inst);
  const fs::path ok = write_ply("ok.ply", std::vector<float>{0.f, 4.f, 255.f}, std::vector<double>{-1.0, 3.0, 7.0});
  const LabelledCloud cloud = ReadCloud(ok);
  EXPECT_EQ(cloud.label, (std::vector<std::uint8_t>{0, 4, 255}));
  EXPECT_EQ(cloud.instance, (std::vector<std::int32_t>{-1, 3, 7}));

  // PCD (PCL's PointXYZL stores label as U4).
  WriteFileAtomic(dir / "wide.pcd", "FIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F U\nPOINTS 2\nDATA ascii\n"
                                    "0 0 0 3\n1 0 0 300\n");
  EXPECT_EQ(ErrorOf(dir / "wide.pcd"),
            (dir / "wide.pcd").string() + ": point 1 field 'label' (U32): value 300 must be a whole number in 0..255");
  WriteFileAtomic(dir / "frac.pcd", "FIELDS x y z instance\nSIZE 4 4 4 4\nTYPE F F F F\nPOINTS 1\nDATA ascii\n"
                                    "0 0 0 2.5\n");
  EXPECT_NE(ErrorOf(dir / "frac.pcd").find("point 0 field 'instance' (F32): value 2.5 must be a whole number"),
            std::string::npos)
      << ErrorOf(dir / "frac.pcd");
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mavis
