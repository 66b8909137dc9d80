#include "datasets/capture_log.h"

#include <filesystem>
#include <regex>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

fs::path TempDir(const std::string& name) {
  const fs::path dir = fs::path(testing::TempDir()) / ("capture_log_test_" + name);
  fs::remove_all(dir);
  return dir;
}

CaptureLog Metadata() {
  CaptureLog meta;
  meta.camera = Camera::OpenCV(32, 24, 30.5, 31.25, 16.1, 11.9, -0.1, 0.01, 0.001, -0.002);
  meta.frame_rate = 15;
  meta.exposure = 0.004;
  meta.source = "test";
  meta.sparse_points = {{{1.0 / 3, 2, -3}, {10, 20, 30}, 0.25}, {{4, 5, 6}, {255, 0, 1}, -1}};
  meta.imu = {{0.0, {0.1, 0.2, 9.81}, {0.01, -0.02, 0.03}}, {0.005, {0.0, 0.0, 9.8}, {0.0, 0.0, 0.1}}};
  return meta;
}

// A three-frame log with ground truth, IMU and one LiDAR file.
fs::path WriteSampleLog(const std::string& name) {
  const fs::path dir = TempDir(name);
  CaptureLogWriter writer(dir);
  for (int i = 0; i < 3; ++i) {
    CaptureFrame f;
    f.id = 10 + i;
    f.timestamp = 100.0 + i / 15.0;
    f.exposure = 0.004;
    if (i == 1) f.blur_px = 1.75;
    f.instance = i == 2 ? 4 : -1;
    f.world_from_cam = Rigid3d(Eigen::Quaterniond(1, 0.1 * i, 0.2, 0.3), Eigen::Vector3d(i, 2.0 * i, 1.5));
    f.world_from_cam_gt = Rigid3d(Eigen::Quaterniond(1, 0.1 * i, 0.2, 0.31), Eigen::Vector3d(i, 2.0 * i, 1.49));
    writer.AddFrame(f, cv::Mat(24, 32, CV_8UC3, cv::Scalar(i * 40, 20, 200)));
  }
  WriteFileAtomic(writer.staging_dir() / "lidar" / "000000.ply", "ply\n");
  EXPECT_FALSE(fs::exists(dir));
  writer.Finish(Metadata());
  return dir;
}

std::string ErrorOf(const fs::path& dir) {
  try {
    ReadCaptureLog(dir);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

void Replace(const fs::path& file, const std::string& from, const std::string& to) {
  std::string text = ReadTextFile(file);
  const std::size_t at = text.find(from);
  ASSERT_NE(at, std::string::npos) << from;
  text.replace(at, from.size(), to);
  WriteFileAtomic(file, text);
}

TEST(CaptureLog, WriteThenReadRestoresEverything) {
  const fs::path dir = WriteSampleLog("roundtrip");
  const CaptureLog log = ReadCaptureLog(dir);
  const CaptureLog meta = Metadata();
  EXPECT_EQ(log.camera.model, meta.camera.model);
  EXPECT_EQ(log.camera.params, meta.camera.params);
  EXPECT_EQ(log.camera.width, 32);
  EXPECT_EQ(log.frame_rate, 15);
  EXPECT_EQ(log.exposure, 0.004);
  EXPECT_EQ(log.source, "test");
  ASSERT_EQ(log.frames.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    const CaptureFrame& f = log.frames[i];
    EXPECT_EQ(f.id, 10 + i);
    EXPECT_EQ(f.timestamp, 100.0 + i / 15.0);
    EXPECT_EQ(f.image, fmt::format("frames/{:06d}.png", 10 + i));
    EXPECT_TRUE(fs::is_regular_file(FrameImagePath(dir, f)));
    EXPECT_EQ(f.instance, i == 2 ? 4 : -1);
    EXPECT_EQ(std::isnan(f.blur_px), i != 1);
    const Rigid3d expected(Eigen::Quaterniond(1, 0.1 * i, 0.2, 0.3), Eigen::Vector3d(i, 2.0 * i, 1.5));
    EXPECT_EQ(f.world_from_cam.translation, expected.translation);
    EXPECT_EQ(f.world_from_cam.rotation.coeffs(), expected.rotation.coeffs());
    ASSERT_TRUE(f.world_from_cam_gt);
    EXPECT_EQ(f.world_from_cam_gt->translation.z(), 1.49);
  }
  EXPECT_EQ(log.frames[1].blur_px, 1.75);
  ASSERT_EQ(log.imu.size(), 2u);
  EXPECT_EQ(log.imu[0].accel, Eigen::Vector3d(0.1, 0.2, 9.81));
  EXPECT_EQ(log.imu[1].gyro, Eigen::Vector3d(0, 0, 0.1));
  EXPECT_EQ(log.lidar, std::vector<std::string>{"lidar/000000.ply"});
  ASSERT_EQ(log.sparse_points.size(), 2u);
  EXPECT_EQ(log.sparse_points[0].xyz, Eigen::Vector3d(1.0 / 3, 2, -3));
  EXPECT_EQ(log.sparse_points[1].rgb, (std::array<std::uint8_t, 3>{255, 0, 1}));
  EXPECT_EQ(log.sparse_points[0].error, 0.25);
  EXPECT_EQ(ReadTextFile(dir / "frames.csv").substr(0, 45), "id,timestamp,image,exposure,blur_px,instance\n");
  fs::remove_all(dir);
}

TEST(CaptureLog, WriterLeavesNothingWithoutFinish) {
  const fs::path dir = TempDir("unfinished");
  fs::path staging;
  {
    CaptureLogWriter writer(dir);
    staging = writer.staging_dir();
    writer.AddFrame(CaptureFrame{}, cv::Mat(4, 4, CV_8UC1, cv::Scalar(0)));
    EXPECT_THROW(writer.AddFrame(CaptureFrame{}, cv::Mat(4, 4, CV_8UC1)), InputError);  // duplicate id
  }
  EXPECT_FALSE(fs::exists(dir));
  EXPECT_FALSE(fs::exists(staging));
}

TEST(CaptureLog, WriterRejectsEscapingImagePath) {
  const fs::path dir = TempDir("escape_write");
  CaptureLogWriter writer(dir);
  CaptureFrame f;
  f.image = "../outside.png";
  EXPECT_THROW(writer.AddFrame(f, cv::Mat(4, 4, CV_8UC1)), InputError);
  EXPECT_FALSE(fs::exists(dir.parent_path() / "outside.png"));
}

TEST(CaptureLog, WriterRejectsRepeatedTimestamps) {
  const fs::path dir = TempDir("same_time");
  CaptureLogWriter writer(dir);
  CaptureFrame f;
  f.id = 0;
  f.timestamp = 2.5;
  writer.AddFrame(f, cv::Mat(4, 4, CV_8UC1, cv::Scalar(0)));
  f.id = 1;
  f.world_from_cam.translation.x() = 1.0;
  try {
    writer.AddFrame(f, cv::Mat(4, 4, CV_8UC1, cv::Scalar(0)));
    ADD_FAILURE() << "a second frame at 2.5 s was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()),
              "capture log: frame 1 has timestamp 2.5, as frame 0 has; each frame needs its own time");
  }
}

// Two frames on one pose (hand-edited frames.csv, or timestamps within the matching tolerance):
// the second would silently take the first frame's pose.
TEST(CaptureLog, EachPoseServesOneFrame) {
  for (const char* time : {"100", "100.0000004"}) {
    const fs::path dir = WriteSampleLog("shared_pose");
    const std::string csv = ReadTextFile(dir / "frames.csv");
    WriteFileAtomic(dir / "frames.csv",
                    std::regex_replace(csv, std::regex("\n11,[^,]*,"), std::string("\n11,") + time + ","));
    const std::string message = ErrorOf(dir);
    EXPECT_TRUE(std::regex_search(message, std::regex(std::string("frames.csv:3: frame 11 at timestamp ") + time +
                                                      " matches the pose at 100 in .*poses.tum, which frame 10 "
                                                      "\\(line 2\\) already uses")))
        << message;
    fs::remove_all(dir);
  }
}

struct Corruption {
  const char* name;
  const char* file;
  const char* from;
  const char* to;
  const char* expected;  // regex the message must match
};

class CaptureLogErrors : public testing::TestWithParam<Corruption> {};

TEST_P(CaptureLogErrors, NameFileLineAndField) {
  const Corruption& c = GetParam();
  const fs::path dir = WriteSampleLog(std::string("err_") + c.name);
  Replace(dir / c.file, c.from, c.to);
  const std::string message = ErrorOf(dir);
  EXPECT_TRUE(std::regex_search(message, std::regex(c.expected))) << message;
  EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(
    Malformed, CaptureLogErrors,
    testing::Values(
        Corruption{"missing_key", "capture.json", "\"frame_rate\"", "\"fps\"", "capture.json: missing key 'frame_rate'"},
        Corruption{"wrong_type", "capture.json", "\"width\": 32", "\"width\": \"32\"",
                   "capture.json: camera: key 'width' must be an integer, got string"},
        Corruption{"bad_model", "capture.json", "\"OPENCV\"", "\"FISHEYE\"", "camera: key 'model': unsupported camera model 'FISHEYE'"},
        Corruption{"bad_json", "capture.json", "{", "[", "capture.json: not valid JSON"},
        Corruption{"nan_pose", "poses.tum", " 1.5 ", " nan ", "poses.tum:2: field tz is nan, must be finite"},
        Corruption{"seven_fields", "poses.tum", " 1.5 ", " ", "poses.tum:2: expected 8 fields"},
        Corruption{"repeated_pose_time", "poses.tum", "\n100.0666", "\n100 0 0 0 0 0 0 1\n100.0666",
                   "poses.tum:3: timestamp 100 repeats the timestamp of line 2"},
        Corruption{"no_pose", "frames.csv", "11,100.0666", "11,200.0666", "frames.csv:3: frame 11 at timestamp 200.0666[0-9]* has no pose"},
        Corruption{"escape", "frames.csv", "frames/000011.png", "../000011.png",
                   "frames.csv:3: field 'image': path '../000011.png' escapes the dataset folder"},
        Corruption{"missing_image", "frames.csv", "frames/000011.png", "frames/nope.png",
                   "frames.csv:3: field 'image': 'frames/nope.png': no such image file"},
        Corruption{"bad_number", "frames.csv", ",1.75,", ",fast,", "frames.csv:3: field 'blur_px' = 'fast' is not a number"},
        Corruption{"few_fields", "frames.csv", ",1.75,-1", ",1.75", "frames.csv:3: expected 6 fields"},
        Corruption{"bad_header", "frames.csv", "blur_px", "blur", "frames.csv:1: header must be"},
        Corruption{"dup_id", "frames.csv", "11,", "10,", "frames.csv:3: field 'id' = 10 appears twice"},
        Corruption{"imu_nan", "imu.csv", "9.81", "inf", "imu.csv:2: field 'az' = inf must be finite"},
        Corruption{"lidar_escape", "capture.json", "\"lidar/000000.ply\"", "\"../x.ply\"", "lidar\\[0\\]: path '../x.ply' escapes"}),
    [](const testing::TestParamInfo<Corruption>& info) { return info.param.name; });

TEST(CaptureLog, MissingFilesAreNamed) {
  const fs::path dir = WriteSampleLog("missing_files");
  fs::remove(dir / "poses.tum");
  EXPECT_TRUE(ErrorOf(dir).find("missing poses.tum") != std::string::npos) << ErrorOf(dir);
  EXPECT_TRUE(ErrorOf(dir / "nope").find("not a capture log folder") != std::string::npos);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mavis
