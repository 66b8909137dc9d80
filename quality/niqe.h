// NIQE (Mittal, Soundararajan and Bovik 2012) exactly as the LIVE MATLAB release computes it,
// in double precision, plus pristine-model fitting and model files (docs/quality.md).
#pragma once

#include <array>
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace mavis {

inline constexpr int kNiqeBlock = 96;      // block side at scale 1 (48 at scale 2)
inline constexpr int kNiqeFeatures = 36;   // 18 per scale

// A multivariate Gaussian over the 36 block features of pristine images.
struct NiqeModel {
  Eigen::Matrix<double, 1, kNiqeFeatures> mu;
  Eigen::Matrix<double, kNiqeFeatures, kNiqeFeatures> cov;
  std::string source;  // file the model came from, for messages
};

// OpenCV YAML with `mu` (1×36) and `cov` (36×36); InputError names the file and field.
NiqeModel LoadNiqeModel(const std::filesystem::path& path);
// Same format, from memory; `where` names the source in errors.
NiqeModel ParseNiqeModel(const std::string& yaml, const std::string& where);
void SaveNiqeModel(const std::filesystem::path& path, const NiqeModel& model);
// The model fitted by scripts/fit-default-niqe-model from quality/models/mavis_default.yml,
// embedded at build time.
const NiqeModel& DefaultNiqeModel();

// MATLAB rgb2gray on 8-bit data (YIQ luma, rounded to uint8), returned as CV_64F on 0–255.
// Accepts 8-bit grey/BGR/BGRA, 16-bit (scaled by 1/257 first) and float 0–1 images.
cv::Mat NiqeGrey(const cv::Mat& image);

// Mean-subtracted contrast-normalised coefficients: 7×7 Gaussian (sigma 7/6), replicate
// border, (I − mu)/(sigma + 1). `grey` is CV_64F; also returns the local sigma when asked.
cv::Mat Mscn(const cv::Mat& grey, cv::Mat* sigma = nullptr);

// MATLAB imresize(im, 0.5) on CV_64F: separable 8-tap antialiased bicubic, half-sample
// symmetric border, output floor(rows/2) × floor(cols/2).
cv::Mat ResizeHalfMatlab(const cv::Mat& image);

// Asymmetric generalised Gaussian fit by moment matching on the grid 0.2:0.001:10.
struct AggdFit {
  double alpha = 0, beta_left = 0, beta_right = 0;
};
// Sufficient statistics of a sample for the fit (so shifted products need no buffer).
struct AggdStats {
  double sum_abs = 0, sum_sq_neg = 0, sum_sq_pos = 0;
  double count_neg = 0, count_pos = 0, count = 0;
  void Add(double x) {
    sum_abs += std::abs(x);
    if (x < 0) {
      sum_sq_neg += x * x;
      count_neg += 1;
    } else if (x > 0) {
      sum_sq_pos += x * x;
      count_pos += 1;
    }
    count += 1;
  }
};
AggdFit FitAggd(const AggdStats& stats);
AggdFit FitAggd(const double* x, std::size_t n);
// Index into the alpha grid minimising (r(alpha) − r_hat)²; binary search on the monotonic r.
int AggdGridIndex(double r_hat);
// The same by scanning every grid value (MATLAB's min), kept to test the search against.
int AggdGridIndexFullScan(double r_hat);
double AggdGridAlpha(int index);

// Block features (rows: blocks, 36 columns, NaN where a fit is undefined) of a grey CV_64F
// image cropped to a multiple of 96. `block_sigma` (optional) gets each block's mean local
// sigma at scale 1, for the pristine-block selection. Throws InputError if smaller than a block.
Eigen::MatrixXd NiqeFeatures(const cv::Mat& grey, std::vector<double>* block_sigma = nullptr,
                             const std::string& where = "image");

// NIQE of an image (any type NiqeGrey accepts) against `model`.
double NiqeScore(const cv::Mat& image, const NiqeModel& model, const std::string& where = "image");
// NIQE from a feature matrix: nanmean, nancov and the pinv distance.
double NiqeDistance(const Eigen::MatrixXd& features, const NiqeModel& model, const std::string& where);

struct NiqeFitOptions {
  double sharpness_fraction = 0.75;  // keep blocks whose mean sigma exceeds this × the image's largest
  void Check() const;
};
// Pristine model from sharp images (estimatemodelparam): selected blocks of every image,
// then the mean and covariance of their finite feature rows. Reads in parallel.
NiqeModel FitNiqeModel(const std::vector<std::filesystem::path>& images, const NiqeFitOptions& options = {});
NiqeModel FitNiqeModel(const std::vector<cv::Mat>& images, const NiqeFitOptions& options = {});

// Image files under each path (folders walked recursively), each folder's files sorted.
std::vector<std::filesystem::path> CollectImages(const std::vector<std::filesystem::path>& paths);

}  // namespace mavis
