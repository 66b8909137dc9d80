#include "datasets/tum.h"

#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

std::string ErrorOf(const std::string& text) {
  try {
    ParseTum(text, "poses.tum");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(Tum, RoundTripIsExactAndByteStable) {
  std::mt19937 rng(7);
  std::normal_distribution<double> n;
  std::vector<TimedPose> poses;
  for (int i = 0; i < 50; ++i) {
    const Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
    poses.push_back({0.1 * i + 1e9, Rigid3d(q, Eigen::Vector3d(n(rng), n(rng), n(rng)))});
  }
  const fs::path path = fs::path(testing::TempDir()) / "tum_roundtrip.tum";
  WriteTum(path, poses);
  const std::vector<TimedPose> back = ReadTum(path);
  ASSERT_EQ(back.size(), poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) {
    EXPECT_EQ(back[i].timestamp, poses[i].timestamp);
    EXPECT_EQ(back[i].pose.translation, poses[i].pose.translation);
    EXPECT_EQ(back[i].pose.rotation.coeffs(), poses[i].pose.rotation.coeffs());
  }
  EXPECT_EQ(FormatTum(back), ReadTextFile(path));
  fs::remove(path);
}

TEST(Tum, ReadsCommentsBlankLinesAndNormalises) {
  const auto poses = ParseTum("# header\n\n1.5 1 2 3 0 0 0 2\r\n  # indented comment\n2 0 0 0 0 0 1 1\n", "x.tum");
  ASSERT_EQ(poses.size(), 2u);
  EXPECT_EQ(poses[0].timestamp, 1.5);
  EXPECT_EQ(poses[0].pose.translation, Eigen::Vector3d(1, 2, 3));
  EXPECT_NEAR(poses[0].pose.rotation.w(), 1.0, 1e-15);
  EXPECT_NEAR(poses[1].pose.rotation.norm(), 1.0, 1e-15);
}

TEST(Tum, MalformedLinesNameFileAndLine) {
  EXPECT_EQ(ErrorOf("# c\n1 2 3 4 0 0 0 1\n1 2 3 4 0 0 0\n"),
            "poses.tum:3: expected 8 fields (timestamp tx ty tz qx qy qz qw), got 7");
  EXPECT_EQ(ErrorOf("1 2 3 4 0 0 0 1 9\n"), "poses.tum:1: expected 8 fields (timestamp tx ty tz qx qy qz qw), got more");
  EXPECT_EQ(ErrorOf("1 nan 3 4 0 0 0 1\n"), "poses.tum:1: field tx is nan, must be finite");
  EXPECT_EQ(ErrorOf("1 2 3 inf 0 0 0 1\n"), "poses.tum:1: field tz is inf, must be finite");
  EXPECT_EQ(ErrorOf("1 2 3 4 0 0 0 0\n"), "poses.tum:1: quaternion (0, 0, 0, 0) has norm 0, cannot be normalised");
  EXPECT_EQ(ErrorOf("1 2 x 4 0 0 0 1\n"), "poses.tum:1: field 3 'x' is not a number");
}

TEST(Tum, RepeatedTimestampNamesBothLines) {
  // Frames are matched to poses by time: a second pose at 1.5 would hand its frame the first one.
  EXPECT_EQ(ErrorOf("# t x y z qx qy qz qw\n1.5 0 0 0 0 0 0 1\n1.6 0 0 0 0 0 0 1\n\n1.5 9 9 9 0 0 0 1\n"),
            "poses.tum:5: timestamp 1.5 repeats the timestamp of line 2; each pose needs its own time");
  EXPECT_EQ(ErrorOf("0 0 0 0 0 0 0 1\n-0 1 1 1 0 0 0 1\n"),
            "poses.tum:2: timestamp -0 repeats the timestamp of line 1; each pose needs its own time");
  // Out of order is fine, only repeats are not.
  EXPECT_EQ(ParseTum("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "x.tum").size(), 2u);
}

TEST(Tum, MissingFileIsInputError) {
  EXPECT_THROW(ReadTum("/nonexistent/poses.tum"), InputError);
}

TEST(Tum, WriteRefusesNonFinitePoses) {
  std::vector<TimedPose> poses(1);
  poses[0].pose.translation.x() = std::nan("");
  const fs::path path = fs::path(testing::TempDir()) / "tum_nan.tum";
  EXPECT_THROW(WriteTum(path, poses), InputError);
  EXPECT_FALSE(fs::exists(path));
}

}  // namespace
}  // namespace mavis
