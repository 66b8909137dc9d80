// Keypoints and descriptors of one frame (OpenCV SIFT, or ORB for speed).
#pragma once

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace mavis {

struct FeatureOptions {
  std::string type = "sift";        // "sift" or "orb"
  int max_features = 4000;          // per frame, strongest first
  double analysis_scale = 1.0;      // frames are resized by this factor before detection, (0, 1]
  double contrast_threshold = 0.02; // SIFT only; OpenCV's default 0.04 finds too few on dim renders
  void Check() const;               // throws InputError naming the field
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(FeatureOptions, type, max_features, analysis_scale, contrast_threshold)

struct FrameFeatures {
  std::vector<Eigen::Vector2d> keypoints;  // full-resolution pixels, as observed (distorted)
  cv::Mat descriptors;                     // one row per keypoint: CV_32F (SIFT) or CV_8U (ORB)
};

// Detects on a grey or BGR(A) 8/16-bit image.
FrameFeatures ExtractFeatures(const FeatureOptions& options, const cv::Mat& image);

}  // namespace mavis
