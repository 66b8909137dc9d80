#include "recon/features.h"

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace mavis {

void FeatureOptions::Check() const {
  MAVIS_CHECK_INPUT(type == "sift" || type == "orb", "features.type: '{}' is not sift or orb", type);
  MAVIS_CHECK_INPUT(max_features > 0, "features.max_features: {} must be positive", max_features);
  MAVIS_CHECK_INPUT(analysis_scale > 0 && analysis_scale <= 1, "features.analysis_scale: {} is not in (0, 1]",
                    analysis_scale);
  MAVIS_CHECK_INPUT(contrast_threshold > 0, "features.contrast_threshold: {} must be positive", contrast_threshold);
}

FrameFeatures ExtractFeatures(const FeatureOptions& o, const cv::Mat& image) {
  o.Check();
  cv::Mat grey;
  if (image.channels() == 1) grey = image;
  else cv::cvtColor(image, grey, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  if (grey.depth() == CV_16U) grey.convertTo(grey, CV_8U, 1.0 / 257.0);
  if (o.analysis_scale < 1.0) cv::resize(grey, grey, cv::Size(), o.analysis_scale, o.analysis_scale, cv::INTER_AREA);
  cv::Ptr<cv::Feature2D> detector;
  if (o.type == "sift") detector = cv::SIFT::create(o.max_features, 3, o.contrast_threshold);
  else detector = cv::ORB::create(o.max_features);
  std::vector<cv::KeyPoint> keypoints;
  FrameFeatures out;
  detector->detectAndCompute(grey, cv::noArray(), keypoints, out.descriptors);
  // cv::resize maps pixel centres, so x_full = (x + 0.5) / s - 0.5.
  const double s = o.analysis_scale;
  out.keypoints.reserve(keypoints.size());
  for (const cv::KeyPoint& kp : keypoints) out.keypoints.emplace_back((kp.pt.x + 0.5) / s - 0.5, (kp.pt.y + 0.5) / s - 0.5);
  return out;
}

}  // namespace mavis
