// Small synthetic datasets (COLMAP text, nerfstudio, image folder) for the format tests.
#pragma once

#include <filesystem>
#include <random>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/fs.h"
#include "core/image.h"
#include "datasets/colmap.h"
#include "datasets/nerfstudio.h"
#include "datasets/tum.h"

namespace mavis::test {

inline std::filesystem::path FreshDir(const std::string& name) {
  const std::filesystem::path dir = std::filesystem::path(testing::TempDir()) / ("formats_" + name);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

inline cv::Mat TestImage(int i, int width = 8, int height = 6) {
  return cv::Mat(height, width, CV_8UC3, cv::Scalar(10 * i, 100, 200 - 10 * i));
}

inline Rigid3d RandomPose(std::mt19937& rng) {
  std::normal_distribution<double> n;
  return Rigid3d(Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)), Eigen::Vector3d(n(rng), n(rng), n(rng)));
}

// DIR/sparse/0/*.txt in COLMAP's own spelling (precision 17) with 3 images, 2 points, and DIR/images/.
inline void WriteColmapDataset(const std::filesystem::path& dir, ColmapFormat format = ColmapFormat::kText) {
  std::mt19937 rng(21);
  ColmapModel model;
  model.cameras.push_back({1, Camera::OpenCV(8, 6, 7.5, 7.25, 4.1, 2.9, -0.05, 0.01, 0.001, -0.002)});
  for (std::uint32_t i = 0; i < 3; ++i) {
    ColmapImage im;
    im.id = 3 - i;  // ids against name order, to check the frame order
    im.cam_from_world = RandomPose(rng);
    im.name = "img_" + std::to_string(i) + ".png";
    im.points2d = {{1.5, 2.5}, {3.25, 4.75}};
    im.point3d_ids = {1, -1};
    model.images.push_back(im);
    WriteImage(dir / "images" / im.name, TestImage(static_cast<int>(i)));
  }
  model.points.push_back({1, {0.1, 0.2, 3.0}, {255, 128, 0}, 0.75, {{3, 0}, {2, 0}, {1, 0}}});
  model.points.push_back({2, {-1.0 / 3, 1e-3, 4.5}, {1, 2, 3}, 1.25, {}});
  WriteColmapModel(dir / "sparse" / "0", model, format);
}

// DIR/transforms.json (shared OPENCV intrinsics, an extra key) and DIR/images/.
inline void WriteNerfstudioDataset(const std::filesystem::path& dir) {
  std::mt19937 rng(22);
  NerfstudioDataset ds;
  ds.json["applied_transform"] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}};
  for (int i = 0; i < 3; ++i) {
    NerfstudioFrame f;
    f.file_path = "images/frame_" + std::to_string(i) + ".png";
    f.world_from_cam = RandomPose(rng);
    f.camera = Camera::OpenCV(8, 6, 7.5, 7.5, 4, 3, 0.02, 0, 0, 0);
    ds.frames.push_back(f);
    WriteImage(dir / f.file_path, TestImage(i));
  }
  WriteNerfstudio(dir / "transforms.json", ds);
}

// DIR/*.png, DIR/poses.tum (world_from_cam) and DIR/camera.json.
inline void WriteImageDataset(const std::filesystem::path& dir, int n = 3) {
  std::mt19937 rng(23);
  std::vector<TimedPose> poses;
  for (int i = 0; i < n; ++i) {
    WriteImage(dir / ("shot_" + std::to_string(i) + ".png"), TestImage(i));
    poses.push_back({100 + 0.5 * i, RandomPose(rng)});
  }
  WriteTum(dir / "poses.tum", poses);
  WriteFileAtomic(dir / "camera.json", R"({"model": "PINHOLE", "width": 8, "height": 6, "params": [7, 7, 4, 3]})");
}

}  // namespace mavis::test
