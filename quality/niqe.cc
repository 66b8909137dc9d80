// Hand-written: no library implements NIQE (OpenCV has none), and conformance with the LIVE
// MATLAB release needs its exact steps (shared/niqe/REFERENCE.md) in double precision.
#include "quality/niqe.h"

#include <algorithm>
#include <atomic>
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string_view>

#include <Eigen/Eigenvalues>
#include <opencv2/imgproc.hpp>
#include <yaml-cpp/eventhandler.h>
#include <yaml-cpp/yaml.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "core/parallel.h"

namespace mavis {

extern const char kDefaultNiqeModelYaml[];

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr int kGridSize = 9801;  // 0.2:0.001:10

// r(alpha) and the gamma values the fit needs, for every grid alpha, computed once.
struct AggdGrid {
  std::array<double, kGridSize> alpha, r, g1, g2, g3;
  AggdGrid() {
    for (int k = 0; k < kGridSize; ++k) {
      const double a = 0.2 + k * 0.001;
      alpha[k] = a;
      g1[k] = std::tgamma(1 / a);
      g2[k] = std::tgamma(2 / a);
      g3[k] = std::tgamma(3 / a);
      r[k] = g2[k] * g2[k] / (g1[k] * g3[k]);
    }
  }
};

const AggdGrid& Grid() {
  static const AggdGrid grid;
  return grid;
}

// The 1-D factor of the 7×7 window: the normalised 2-D Gaussian is its outer product.
std::array<double, 7> GaussianTaps() {
  std::array<double, 7> w{};
  const double s = 7.0 / 6.0;
  double sum = 0;
  for (int i = 0; i < 7; ++i) sum += w[i] = std::exp(-(i - 3.0) * (i - 3.0) / (2 * s * s));
  for (double& v : w) v /= sum;
  return w;
}

// Rows per ParallelFor chunk: enough work per task that small images stay on one thread.
constexpr std::size_t kRowGrain = 32;

// Image-sized buffers reused across calls: fresh multi-megabyte allocations cost more in page
// faults than the filtering. A locked pool, not thread_local, because TBB may run another
// image's scoring on a thread that is waiting inside this one.
class Scratch {
 public:
  Scratch(int rows, int cols) {
    {
      std::lock_guard<std::mutex> lock(PoolMutex());
      if (!Pool().empty()) {
        buffer_ = std::move(Pool().back());
        Pool().pop_back();
      }
    }
    const std::size_t n = static_cast<std::size_t>(rows) * cols;
    if (buffer_.size() < n) buffer_.resize(n);
    mat_ = cv::Mat(rows, cols, CV_64F, buffer_.data());
  }
  ~Scratch() {
    std::lock_guard<std::mutex> lock(PoolMutex());
    if (Pool().size() < 64) Pool().push_back(std::move(buffer_));
  }
  Scratch(const Scratch&) = delete;
  Scratch& operator=(const Scratch&) = delete;
  cv::Mat& mat() { return mat_; }

 private:
  static std::vector<std::vector<double>>& Pool() {
    static std::vector<std::vector<double>> pool;
    return pool;
  }
  static std::mutex& PoolMutex() {
    static std::mutex mutex;
    return mutex;
  }
  std::vector<double> buffer_;
  cv::Mat mat_;
};

}  // namespace

double AggdGridAlpha(int index) { return Grid().alpha[index]; }

int AggdGridIndexFullScan(double r_hat) {
  const AggdGrid& g = Grid();
  int best = 0;
  double best_err = (g.r[0] - r_hat) * (g.r[0] - r_hat);
  for (int k = 1; k < kGridSize; ++k) {
    const double err = (g.r[k] - r_hat) * (g.r[k] - r_hat);
    if (err < best_err) {  // NaN never wins: all-NaN gives index 0, as MATLAB's min does
      best_err = err;
      best = k;
    }
  }
  return best;
}

int AggdGridIndex(double r_hat) {
  if (std::isnan(r_hat)) return 0;
  const AggdGrid& g = Grid();
  const int k = static_cast<int>(std::lower_bound(g.r.begin(), g.r.end(), r_hat) - g.r.begin());
  // The minimiser is next to the crossing; the first of equal errors wins, as in the scan.
  int best = -1;
  double best_err = 0;
  for (int j = std::max(0, k - 2); j <= std::min(kGridSize - 1, k + 1); ++j) {
    const double err = (g.r[j] - r_hat) * (g.r[j] - r_hat);
    if (best < 0 || err < best_err) {
      best_err = err;
      best = j;
    }
  }
  return best;
}

AggdFit FitAggd(const AggdStats& s) {
  const double left = std::sqrt(s.sum_sq_neg / s.count_neg);  // NaN when no negative sample
  const double right = std::sqrt(s.sum_sq_pos / s.count_pos);
  const double gamma_hat = left / right;
  const double mean_abs = s.sum_abs / s.count;
  const double r_hat = mean_abs * mean_abs / ((s.sum_sq_neg + s.sum_sq_pos) / s.count);
  const double g2 = gamma_hat * gamma_hat;
  const double r_hat_norm = r_hat * (g2 * gamma_hat + 1) * (gamma_hat + 1) / ((g2 + 1) * (g2 + 1));
  const int k = AggdGridIndex(r_hat_norm);
  const AggdGrid& grid = Grid();
  const double f = std::sqrt(grid.g1[k] / grid.g3[k]);
  return {grid.alpha[k], left * f, right * f};
}

AggdFit FitAggd(const double* x, std::size_t n) {
  AggdStats s;
  for (std::size_t i = 0; i < n; ++i) s.Add(x[i]);
  return FitAggd(s);
}

cv::Mat NiqeGrey(const cv::Mat& image) {
  MAVIS_CHECK_INPUT(!image.empty(), "empty image");
  cv::Mat u8;
  switch (image.depth()) {
    case CV_8U: u8 = image; break;
    case CV_16U: image.convertTo(u8, CV_8U, 1.0 / 257.0); break;
    case CV_32F:
    case CV_64F: image.convertTo(u8, CV_8U, 255.0); break;
    default: ThrowInput("unsupported image depth {} (want 8-bit, 16-bit or float)", image.depth());
  }
  cv::Mat grey(u8.rows, u8.cols, CV_64F);
  const int channels = u8.channels();
  if (channels == 1) {
    u8.convertTo(grey, CV_64F);
    return grey;
  }
  MAVIS_CHECK_INPUT(channels == 3 || channels == 4, "unsupported channel count {}", channels);
  // First row of inv([1 .956 .621; 1 -.272 -.647; 1 -1.106 1.703]), as MATLAB's rgb2gray.
  constexpr double kR = 0.2989360212937755, kG = 0.5870430744511211, kB = 0.11402090425510328;
  for (int y = 0; y < u8.rows; ++y) {
    const uchar* p = u8.ptr<uchar>(y);
    double* out = grey.ptr<double>(y);
    for (int x = 0; x < u8.cols; ++x, p += channels) {
      const double g = p[2] * kR + p[1] * kG + p[0] * kB;  // BGR(A) order in memory
      out[x] = std::clamp(std::floor(g + 0.5), 0.0, 255.0);
    }
  }
  return grey;
}

namespace {

// Mscn into a preallocated `mscn` (rows × cols of `grey`, any stride).
void MscnInto(const cv::Mat& grey, cv::Mat& mscn, cv::Mat* sigma_out) {
  CV_Assert(grey.type() == CV_64F && mscn.size() == grey.size() && mscn.type() == CV_64F);
  const int rows = grey.rows, cols = grey.cols;
  static const std::array<double, 7> w = GaussianTaps();
  // Horizontal pass of I and I², replicate border.
  Scratch s1(rows, cols), s2(rows, cols);
  cv::Mat &h1 = s1.mat(), &h2 = s2.mat();
  ParallelFor(rows, [&](std::size_t begin, std::size_t end) {
    std::vector<double> pad(cols + 6);
    for (std::size_t y = begin; y < end; ++y) {
      const double* in = grey.ptr<double>(static_cast<int>(y));
      for (int x = 0; x < cols + 6; ++x) pad[x] = in[std::clamp(x - 3, 0, cols - 1)];
      double* o1 = h1.ptr<double>(static_cast<int>(y));
      double* o2 = h2.ptr<double>(static_cast<int>(y));
      for (int x = 0; x < cols; ++x) {
        double s1 = 0, s2 = 0;
        for (int k = 0; k < 7; ++k) {
          const double v = pad[x + k];
          s1 += w[k] * v;
          s2 += w[k] * (v * v);
        }
        o1[x] = s1;
        o2[x] = s2;
      }
    }
  }, kRowGrain);
  // Vertical pass, then (I − mu)/(sigma + 1).
  if (sigma_out) sigma_out->create(rows, cols, CV_64F);
  ParallelFor(rows, [&](std::size_t begin, std::size_t end) {
    std::vector<double> mu(cols), mu2(cols);
    for (std::size_t yy = begin; yy < end; ++yy) {
      const int y = static_cast<int>(yy);
      std::fill(mu.begin(), mu.end(), 0.0);
      std::fill(mu2.begin(), mu2.end(), 0.0);
      for (int k = 0; k < 7; ++k) {
        const int src = std::clamp(y + k - 3, 0, rows - 1);
        const double* a = h1.ptr<double>(src);
        const double* b = h2.ptr<double>(src);
        const double wk = w[k];
        for (int x = 0; x < cols; ++x) {
          mu[x] += wk * a[x];
          mu2[x] += wk * b[x];
        }
      }
      const double* in = grey.ptr<double>(y);
      double* out = mscn.ptr<double>(y);
      double* sig = sigma_out ? sigma_out->ptr<double>(y) : nullptr;
      for (int x = 0; x < cols; ++x) {
        const double s = std::sqrt(std::abs(mu2[x] - mu[x] * mu[x]));
        out[x] = (in[x] - mu[x]) / (s + 1);
        if (sig) sig[x] = s;
      }
    }
  }, kRowGrain);
}

// ResizeHalfMatlab into a preallocated `result` (floor(rows/2) × floor(cols/2)).
void ResizeHalfInto(const cv::Mat& image, cv::Mat& result) {
  CV_Assert(image.type() == CV_64F);
  static constexpr double kTaps[8] = {-0.01171875, -0.03515625, 0.11328125, 0.43359375,
                                      0.43359375,  0.11328125,  -0.03515625, -0.01171875};
  const int rows = image.rows, cols = image.cols, out_rows = rows / 2, out_cols = cols / 2;
  auto mirror = [](int j, int n) {  // half-sample symmetric: -1 → 0, n → n-1
    while (j < 0 || j >= n) j = j < 0 ? -j - 1 : 2 * n - 1 - j;
    return j;
  };
  // Rows first (as imresize does for a scale applied to both dimensions), then columns.
  CV_Assert(result.rows == out_rows && result.cols == out_cols && result.type() == CV_64F);
  Scratch scratch(out_rows, cols);
  cv::Mat& tmp = scratch.mat();
  ParallelFor(out_rows, [&](std::size_t begin, std::size_t end) {
    for (std::size_t ii = begin; ii < end; ++ii) {
      const int i = static_cast<int>(ii);
      double* out = tmp.ptr<double>(i);
      std::fill(out, out + cols, 0.0);
      for (int k = 0; k < 8; ++k) {
        const double* in = image.ptr<double>(mirror(2 * i - 3 + k, rows));
        for (int x = 0; x < cols; ++x) out[x] += kTaps[k] * in[x];
      }
    }
  }, kRowGrain);
  ParallelFor(out_rows, [&](std::size_t begin, std::size_t end) {
    std::vector<double> pad(cols + 8);
    for (std::size_t ii = begin; ii < end; ++ii) {
      const int i = static_cast<int>(ii);
      const double* in = tmp.ptr<double>(i);
      for (int x = 0; x < cols + 8; ++x) pad[x] = in[mirror(x - 3, cols)];
      double* out = result.ptr<double>(i);
      for (int j = 0; j < out_cols; ++j) {
        double s = 0;
        for (int k = 0; k < 8; ++k) s += kTaps[k] * pad[2 * j + k];
        out[j] = s;
      }
    }
  }, kRowGrain);
}

}  // namespace

cv::Mat Mscn(const cv::Mat& grey, cv::Mat* sigma) {
  cv::Mat mscn(grey.rows, grey.cols, CV_64F);
  MscnInto(grey, mscn, sigma);
  return mscn;
}

cv::Mat ResizeHalfMatlab(const cv::Mat& image) {
  CV_Assert(image.type() == CV_64F);
  MAVIS_CHECK_INPUT(image.rows >= 2 && image.cols >= 2, "image {}x{} too small to halve", image.cols, image.rows);
  cv::Mat result(image.rows / 2, image.cols / 2, CV_64F);
  ResizeHalfInto(image, result);
  return result;
}

namespace {

// AggdStats of many samples in 4 lanes without branches (GCC/Clang vector extensions): MSCN
// signs are random, so a branch per sample mispredicts half the time.
typedef double V4d __attribute__((vector_size(32)));
typedef long long V4l __attribute__((vector_size(32)));

struct LaneStats {
  V4d abs{}, sq_neg{}, sq_pos{}, n_neg{}, n_pos{};
  double count = 0;
  void Add(const double* v, int n) {
    const V4d zero{}, one = {1.0, 1.0, 1.0, 1.0};
    const V4l sign_mask = {~(1LL << 63), ~(1LL << 63), ~(1LL << 63), ~(1LL << 63)};
    int j = 0;
    for (; j + 4 <= n; j += 4) {
      V4d x;
      std::memcpy(&x, v + j, sizeof x);
      const V4d sq = x * x;
      const V4l neg = x < zero, pos = x > zero;
      abs += reinterpret_cast<V4d>(reinterpret_cast<V4l>(x) & sign_mask);
      sq_neg += reinterpret_cast<V4d>(reinterpret_cast<V4l>(sq) & neg);
      sq_pos += reinterpret_cast<V4d>(reinterpret_cast<V4l>(sq) & pos);
      n_neg += reinterpret_cast<V4d>(reinterpret_cast<V4l>(one) & neg);
      n_pos += reinterpret_cast<V4d>(reinterpret_cast<V4l>(one) & pos);
    }
    for (; j < n; ++j) {
      const double x = v[j], sq = x * x;
      abs[0] += std::abs(x);
      sq_neg[0] += x < 0 ? sq : 0.0;
      sq_pos[0] += x > 0 ? sq : 0.0;
      n_neg[0] += x < 0 ? 1.0 : 0.0;
      n_pos[0] += x > 0 ? 1.0 : 0.0;
    }
    count += n;
  }
  AggdStats Reduce() const {
    AggdStats s;
    for (int k = 0; k < 4; ++k) {
      s.sum_abs += abs[k];
      s.sum_sq_neg += sq_neg[k];
      s.sum_sq_pos += sq_pos[k];
      s.count_neg += n_neg[k];
      s.count_pos += n_pos[k];
    }
    s.count = count;
    return s;
  }
};

// The 18 features of one block of MSCN coefficients (block copied to `b`, side n).
void BlockFeatures(const double* b, int n, double* feat) {
  const AggdGrid& grid = Grid();
  LaneStats s[5];
  CV_Assert(n <= kNiqeBlock);
  double prod[4][kNiqeBlock];
  double* p[4] = {prod[0], prod[1], prod[2], prod[3]};
  for (int i = 0; i < n; ++i) {
    const double* row = b + i * n;
    const double* up = b + ((i + n - 1) % n) * n;  // shifts wrap inside the block
    for (int j = 0; j < n; ++j) {
      const int left = j == 0 ? n - 1 : j - 1, right = j == n - 1 ? 0 : j + 1;
      const double x = row[j];
      p[0][j] = x * row[left];  // (0, 1)
      p[1][j] = x * up[j];      // (1, 0)
      p[2][j] = x * up[left];   // (1, 1)
      p[3][j] = x * up[right];  // (1, −1)
    }
    s[0].Add(row, n);
    for (int k = 0; k < 4; ++k) s[1 + k].Add(p[k], n);
  }
  const AggdFit f0 = FitAggd(s[0].Reduce());
  feat[0] = f0.alpha;
  feat[1] = (f0.beta_left + f0.beta_right) / 2;
  for (int q = 0; q < 4; ++q) {
    const AggdFit f = FitAggd(s[1 + q].Reduce());
    const int k = static_cast<int>(std::lround((f.alpha - 0.2) / 0.001));
    feat[2 + 4 * q] = f.alpha;
    feat[3 + 4 * q] = (f.beta_right - f.beta_left) * grid.g2[k] / grid.g1[k];
    feat[4 + 4 * q] = f.beta_left;
    feat[5 + 4 * q] = f.beta_right;
  }
}

// Features of every block of `mscn` (block side `n`) into columns [col, col+18) of `out`;
// blocks in column-major order like MATLAB's blkproc + reshape (the order does not change the score).
void ScaleFeatures(const cv::Mat& mscn, int n, int block_rows, int block_cols, int col, Eigen::MatrixXd& out) {
  ParallelFor(static_cast<std::size_t>(block_rows) * block_cols, [&](std::size_t begin, std::size_t end) {
    std::vector<double> block(static_cast<std::size_t>(n) * n);
    double feat[18];
    for (std::size_t idx = begin; idx < end; ++idx) {
      const int bc = static_cast<int>(idx) / block_rows, br = static_cast<int>(idx) % block_rows;
      for (int i = 0; i < n; ++i) {
        const double* src = mscn.ptr<double>(br * n + i) + bc * n;
        std::copy(src, src + n, block.data() + static_cast<std::size_t>(i) * n);
      }
      BlockFeatures(block.data(), n, feat);
      for (int f = 0; f < 18; ++f) out(static_cast<Eigen::Index>(idx), col + f) = feat[f];
    }
  }, 4);
}

}  // namespace

Eigen::MatrixXd NiqeFeatures(const cv::Mat& grey_in, std::vector<double>* block_sigma, const std::string& where) {
  CV_Assert(grey_in.type() == CV_64F);
  const int block_rows = grey_in.rows / kNiqeBlock, block_cols = grey_in.cols / kNiqeBlock;
  MAVIS_CHECK_INPUT(block_rows > 0 && block_cols > 0,
                    "{}: image is {}x{}, smaller than one {} px NIQE block", where, grey_in.cols,
                    grey_in.rows, kNiqeBlock);
  const cv::Mat crop = grey_in(cv::Rect(0, 0, block_cols * kNiqeBlock, block_rows * kNiqeBlock));
  Scratch mscn1(crop.rows, crop.cols), half(crop.rows / 2, crop.cols / 2), mscn2(crop.rows / 2, crop.cols / 2);
  Eigen::MatrixXd features(block_rows * block_cols, kNiqeFeatures);
  for (int scale = 1; scale <= 2; ++scale) {
    cv::Mat sigma;
    const cv::Mat& grey = scale == 1 ? crop : half.mat();
    cv::Mat& mscn = scale == 1 ? mscn1.mat() : mscn2.mat();
    MscnInto(grey, mscn, scale == 1 && block_sigma ? &sigma : nullptr);
    ScaleFeatures(mscn, kNiqeBlock / scale, block_rows, block_cols, 18 * (scale - 1), features);
    if (scale == 1 && block_sigma) {
      block_sigma->assign(static_cast<std::size_t>(block_rows) * block_cols, 0.0);
      for (int bc = 0; bc < block_cols; ++bc) {
        for (int br = 0; br < block_rows; ++br) {
          (*block_sigma)[bc * block_rows + br] =
              cv::mean(sigma(cv::Rect(bc * kNiqeBlock, br * kNiqeBlock, kNiqeBlock, kNiqeBlock)))[0];
        }
      }
    }
    if (scale == 1) ResizeHalfInto(crop, half.mat());
  }
  return features;
}

namespace {

// nanmean over rows, and the covariance (N − 1) of the rows without NaN (nancov 'complete').
void NanMeanCov(const Eigen::MatrixXd& x, Eigen::RowVectorXd* mean, Eigen::MatrixXd* cov, int* complete_rows) {
  const Eigen::Index n = x.rows(), d = x.cols();
  mean->setZero(d);
  for (Eigen::Index c = 0; c < d; ++c) {
    double sum = 0;
    int count = 0;
    for (Eigen::Index r = 0; r < n; ++r) {
      if (!std::isnan(x(r, c))) {
        sum += x(r, c);
        ++count;
      }
    }
    (*mean)(c) = count > 0 ? sum / count : kNaN;
  }
  std::vector<Eigen::Index> keep;
  for (Eigen::Index r = 0; r < n; ++r) {
    if (!x.row(r).hasNaN()) keep.push_back(r);
  }
  *complete_rows = static_cast<int>(keep.size());
  Eigen::MatrixXd complete(keep.size(), d);
  for (std::size_t i = 0; i < keep.size(); ++i) complete.row(i) = x.row(keep[i]);
  cov->setZero(d, d);
  if (keep.empty()) return;
  const Eigen::MatrixXd centred = complete.rowwise() - complete.colwise().mean();
  // MATLAB's cov normalises a single observation by 1 instead of 0.
  *cov = centred.transpose() * centred / std::max<double>(1.0, static_cast<double>(keep.size()) - 1);
}

// MATLAB pinv of a symmetric matrix: eigenvalues below max(size)·norm·eps count as zero.
Eigen::MatrixXd PinvSymmetric(const Eigen::MatrixXd& a) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(a);
  const Eigen::VectorXd& l = eig.eigenvalues();
  const double tol = a.rows() * l.cwiseAbs().maxCoeff() * std::numeric_limits<double>::epsilon();
  Eigen::VectorXd inv(l.size());
  for (Eigen::Index i = 0; i < l.size(); ++i) inv(i) = std::abs(l(i)) > tol ? 1.0 / l(i) : 0.0;
  return eig.eigenvectors() * inv.asDiagonal() * eig.eigenvectors().transpose();
}

}  // namespace

double NiqeDistance(const Eigen::MatrixXd& features, const NiqeModel& model, const std::string& where) {
  Eigen::RowVectorXd mu_d;
  Eigen::MatrixXd cov_d;
  int complete = 0;
  NanMeanCov(features, &mu_d, &cov_d, &complete);
  MAVIS_CHECK_INPUT(complete > 0 && !mu_d.hasNaN(),
                    "{}: no block has defined NIQE features (the image is flat)", where);
  const Eigen::RowVectorXd d = model.mu - mu_d;
  const Eigen::MatrixXd pinv = PinvSymmetric((model.cov + cov_d) / 2);
  return std::sqrt(std::max(0.0, (d * pinv * d.transpose())(0, 0)));
}

double NiqeScore(const cv::Mat& image, const NiqeModel& model, const std::string& where) {
  MAVIS_CHECK_INPUT(!image.empty(), "{}: empty image", where);
  return NiqeDistance(NiqeFeatures(NiqeGrey(image), nullptr, where), model, where);
}

void NiqeFitOptions::Check() const {
  MAVIS_CHECK_INPUT(sharpness_fraction >= 0 && sharpness_fraction < 1,
                    "NiqeFitOptions.sharpness_fraction: {} is not in [0, 1)", sharpness_fraction);
}

namespace {

// The rows of one image's features that pass the sharpness selection of estimatemodelparam.
Eigen::MatrixXd SharpBlocks(const cv::Mat& image, const NiqeFitOptions& options, const std::string& where) {
  std::vector<double> sigma;
  const Eigen::MatrixXd f = NiqeFeatures(NiqeGrey(image), &sigma, where);
  const double threshold = options.sharpness_fraction * *std::max_element(sigma.begin(), sigma.end());
  std::vector<Eigen::Index> keep;
  for (std::size_t i = 0; i < sigma.size(); ++i) {
    if (sigma[i] > threshold) keep.push_back(static_cast<Eigen::Index>(i));
  }
  Eigen::MatrixXd out(keep.size(), f.cols());
  for (std::size_t i = 0; i < keep.size(); ++i) out.row(i) = f.row(keep[i]);
  return out;
}

NiqeModel ModelFromBlocks(const std::vector<Eigen::MatrixXd>& per_image, const std::string& source) {
  Eigen::Index rows = 0;
  for (const auto& m : per_image) rows += m.rows();
  Eigen::MatrixXd all(rows, kNiqeFeatures);
  Eigen::Index r = 0;
  for (const auto& m : per_image) {
    all.middleRows(r, m.rows()) = m;
    r += m.rows();
  }
  Eigen::RowVectorXd mu;
  Eigen::MatrixXd cov;
  int complete = 0;
  NanMeanCov(all, &mu, &cov, &complete);
  MAVIS_CHECK_INPUT(complete >= kNiqeFeatures + 1,
                    "NIQE fit: only {} sharp blocks with defined features; need at least {} (give more or larger images)",
                    complete, kNiqeFeatures + 1);
  NiqeModel model;
  model.mu = mu;
  model.cov = cov;
  model.source = source;
  return model;
}

}  // namespace

NiqeModel FitNiqeModel(const std::vector<cv::Mat>& images, const NiqeFitOptions& options) {
  options.Check();
  std::vector<Eigen::MatrixXd> blocks(images.size());
  ParallelFor(images.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) blocks[i] = SharpBlocks(images[i], options, fmt::format("image {}", i));
  });
  return ModelFromBlocks(blocks, fmt::format("fit of {} images", images.size()));
}

NiqeModel FitNiqeModel(const std::vector<std::filesystem::path>& images, const NiqeFitOptions& options) {
  options.Check();
  std::vector<Eigen::MatrixXd> blocks(images.size());
  ParallelFor(images.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) blocks[i] = SharpBlocks(ReadImageChecked(images[i]), options, images[i].string());
  });
  return ModelFromBlocks(blocks, fmt::format("fit of {} images", images.size()));
}

namespace {

// What ParseNiqeModel reads of one field (mu or cov), gathered from the parser's events.
struct MatrixField {
  bool present = false;  // the key is there with a value that is not null
  bool is_map = false;
  bool alias = false;    // a value read here is a YAML alias
  // The scalars of rows and cols, "" for a value that is no scalar (so no whole number either).
  std::optional<std::string> rows, cols;
  bool has_data = false, data_is_sequence = false;
  std::size_t count = 0;       // values in data
  std::vector<double> values;  // the first kNiqeFeatures² of them
  std::string problem;         // the first value that is no finite number, as an error
};

// Reads the two fields from yaml-cpp's parser events instead of a YAML::Node tree, which
// allocates several objects per value: 1 332 values made a well-formed model take ~6 ms under
// the fuzzer's ASan (docs/fuzzing.md). The first occurrence of a key counts, as for the lookup
// of a key in a YAML::Node; everything else is skipped whatever its nesting.
class ModelEvents : public YAML::EventHandler {
 public:
  bool root_is_map = false;
  MatrixField mu, cov;

  void OnDocumentStart(const YAML::Mark&) override {}
  void OnDocumentEnd() override {}
  void OnNull(const YAML::Mark&, YAML::anchor_t) override { Value(Kind::kNull, nullptr); }
  void OnAlias(const YAML::Mark&, YAML::anchor_t) override { Value(Kind::kAlias, nullptr); }
  void OnScalar(const YAML::Mark&, const std::string&, YAML::anchor_t, const std::string& value) override {
    Value(Kind::kScalar, &value);
  }
  void OnSequenceStart(const YAML::Mark&, const std::string&, YAML::anchor_t, YAML::EmitterStyle::value) override {
    Value(Kind::kSequence, nullptr);
  }
  void OnMapStart(const YAML::Mark&, const std::string&, YAML::anchor_t, YAML::EmitterStyle::value) override {
    Value(Kind::kMap, nullptr);
  }
  void OnSequenceEnd() override { stack_.pop_back(); }
  void OnMapEnd() override { stack_.pop_back(); }

 private:
  enum class Kind { kScalar, kNull, kAlias, kSequence, kMap };
  enum class Role { kSkip, kRoot, kMatrix, kData };
  // One open mapping or sequence; for a mapping that is read, whether the next event is a key,
  // the key whose value comes next ("" for one that is no scalar) and the keys met so far.
  struct Frame {
    Role role;
    MatrixField* field = nullptr;
    bool want_key = true;
    std::string key;
    std::set<std::string> seen;
  };

  void Value(Kind kind, const std::string* scalar) {
    Role child = Role::kSkip;
    MatrixField* field = nullptr;
    if (stack_.empty()) {
      root_is_map = kind == Kind::kMap;
      if (root_is_map) child = Role::kRoot;
    } else if (Frame& top = stack_.back(); (top.role == Role::kRoot || top.role == Role::kMatrix) && top.want_key) {
      top.key = kind == Kind::kScalar ? *scalar : "";
      top.want_key = false;
    } else {
      if (top.role == Role::kRoot) {
        field = top.key == "mu" ? &mu : top.key == "cov" ? &cov : nullptr;
        if (field != nullptr && top.seen.insert(top.key).second) child = Field(*field, kind);
      } else if (top.role == Role::kMatrix) {
        field = top.field;
        if (top.seen.insert(top.key).second) child = MatrixKey(*field, top.key, kind, scalar);
      } else if (top.role == Role::kData) {
        Element(*top.field, kind, scalar);
      }
      top.want_key = true;
    }
    if (kind == Kind::kSequence || kind == Kind::kMap) stack_.push_back(Frame{child, field, true, "", {}});
  }

  Role Field(MatrixField& f, Kind kind) {
    f.present = kind != Kind::kNull;
    f.alias = kind == Kind::kAlias;
    f.is_map = kind == Kind::kMap;
    return f.is_map ? Role::kMatrix : Role::kSkip;
  }

  Role MatrixKey(MatrixField& f, const std::string& key, Kind kind, const std::string* scalar) {
    f.alias |= kind == Kind::kAlias && (key == "rows" || key == "cols" || key == "data");
    if (key == "rows") f.rows = kind == Kind::kScalar ? *scalar : "";
    if (key == "cols") f.cols = kind == Kind::kScalar ? *scalar : "";
    if (key != "data") return Role::kSkip;
    f.has_data = true;
    f.data_is_sequence = kind == Kind::kSequence;
    if (f.data_is_sequence) f.values.reserve(static_cast<std::size_t>(kNiqeFeatures * kNiqeFeatures));
    return f.data_is_sequence ? Role::kData : Role::kSkip;
  }

  void Element(MatrixField& f, Kind kind, const std::string* scalar) {
    const std::size_t i = f.count++;
    f.alias |= kind == Kind::kAlias;
    if (!f.problem.empty()) return;
    // from_chars, not a stringstream per value as yaml-cpp's as<double>() converts.
    double v = 0;
    std::string_view t = kind == Kind::kScalar ? std::string_view(*scalar) : std::string_view();
    if (!t.empty() && t.front() == '+') t.remove_prefix(1);
    const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
    if (t.empty() || ec != std::errc() || end != t.data() + t.size()) {
      f.problem = fmt::format("value {} is not a number", i);
    } else if (!std::isfinite(v)) {
      f.problem = "has non-finite values";
    } else if (f.values.size() < static_cast<std::size_t>(kNiqeFeatures * kNiqeFeatures)) {
      f.values.push_back(v);
    }
  }

  std::vector<Frame> stack_;
};

// The field's values, checked against the expected shape.
std::vector<double> MatrixValues(const MatrixField& f, const char* name, int rows, int cols, const std::string& where) {
  MAVIS_CHECK_INPUT(f.present, "{}: field '{}' is missing", where, name);
  MAVIS_CHECK_INPUT(!f.alias, "{}: field '{}' uses a YAML alias, which a NIQE model does not", where, name);
  MAVIS_CHECK_INPUT(f.is_map && f.rows && f.cols && f.has_data,
                    "{}: field '{}' is not an opencv-matrix (rows, cols, data)", where, name);
  long long r = 0, c = 0;
  try {
    r = YAML::Node(*f.rows).as<long long>();
    c = YAML::Node(*f.cols).as<long long>();
  } catch (const YAML::Exception&) {
    ThrowInput("{}: field '{}' has no whole rows and cols", where, name);
  }
  MAVIS_CHECK_INPUT(r == rows && c == cols, "{}: field '{}' is {}x{}, expected {}x{}", where, name, r, c, rows, cols);
  MAVIS_CHECK_INPUT(f.data_is_sequence && f.count == static_cast<std::size_t>(rows) * cols,
                    "{}: field '{}' has {} values, expected {}", where, name, f.data_is_sequence ? f.count : 0,
                    rows * cols);
  MAVIS_CHECK_INPUT(f.problem.empty(), "{}: field '{}' {}", where, name, f.problem);
  return f.values;
}

}  // namespace

// OpenCV's YAML layout (`!!opencv-matrix` with rows, cols, dt, data) read with yaml-cpp:
// OpenCV 4.6's own parser loops forever on some corrupt files (docs/fuzzing.md).
NiqeModel ParseNiqeModel(const std::string& yaml, const std::string& where) {
  std::istringstream in(yaml);
  // OpenCV writes "%YAML:1.0", which is no YAML directive; the document follows on the next line
  // (read from its newline, so that yaml-cpp's line numbers stay the file's).
  if (yaml.rfind("%YAML:", 0) == 0) in.seekg(static_cast<std::streamoff>(std::min(yaml.find('\n'), yaml.size())));
  ModelEvents events;
  try {
    YAML::Parser parser(in);
    parser.HandleNextDocument(events);
  } catch (const YAML::Exception& e) {
    ThrowInput("{}: not a YAML file: {}", where, e.what());
  }
  MAVIS_CHECK_INPUT(events.root_is_map, "{}: not a YAML mapping with the fields 'mu' and 'cov'", where);
  const std::vector<double> mu = MatrixValues(events.mu, "mu", 1, kNiqeFeatures, where);
  const std::vector<double> cov = MatrixValues(events.cov, "cov", kNiqeFeatures, kNiqeFeatures, where);
  NiqeModel model;
  for (int c = 0; c < kNiqeFeatures; ++c) model.mu(c) = mu[c];
  for (int r = 0; r < kNiqeFeatures; ++r) {
    for (int c = 0; c < kNiqeFeatures; ++c) model.cov(r, c) = cov[r * kNiqeFeatures + c];
  }
  const double asym = (model.cov - model.cov.transpose()).cwiseAbs().maxCoeff();
  MAVIS_CHECK_INPUT(asym <= 1e-9 * std::max(1.0, model.cov.cwiseAbs().maxCoeff()),
                    "{}: field 'cov' is not symmetric (max asymmetry {})", where, asym);
  model.source = where;
  return model;
}

NiqeModel LoadNiqeModel(const std::filesystem::path& path) {
  return ParseNiqeModel(ReadTextFile(path), path.string());
}

void SaveNiqeModel(const std::filesystem::path& path, const NiqeModel& model) {
  cv::FileStorage fs(".yml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML);
  cv::Mat mu(1, kNiqeFeatures, CV_64F), cov(kNiqeFeatures, kNiqeFeatures, CV_64F);
  for (int c = 0; c < kNiqeFeatures; ++c) mu.at<double>(0, c) = model.mu(c);
  for (int r = 0; r < kNiqeFeatures; ++r) {
    for (int c = 0; c < kNiqeFeatures; ++c) cov.at<double>(r, c) = model.cov(r, c);
  }
  fs.writeComment("NIQE pristine model (mavis): mu 1x36, cov 36x36; " + model.source);
  fs << "mu" << mu << "cov" << cov;
  WriteFileAtomic(path, fs.releaseAndGetString());
}

const NiqeModel& DefaultNiqeModel() {
  static const NiqeModel model = [] {
    MAVIS_CHECK_INPUT(kDefaultNiqeModelYaml[0] != '\0',
                      "this build has no default NIQE model (quality/models/mavis_default.yml was missing at "
                      "build time; run scripts/fit-default-niqe-model or pass --model FILE)");
    return ParseNiqeModel(kDefaultNiqeModelYaml, "built-in default NIQE model");
  }();
  return model;
}

std::vector<std::filesystem::path> CollectImages(const std::vector<std::filesystem::path>& paths) {
  std::vector<std::filesystem::path> out;
  for (const auto& p : paths) {
    if (!std::filesystem::is_directory(p)) {
      out.push_back(p);  // a named file is scored (or reported) whatever its extension
      continue;
    }
    std::vector<std::filesystem::path> found;
    for (const auto& e : std::filesystem::recursive_directory_iterator(p)) {
      if (e.is_regular_file() && IsImageFile(e.path())) found.push_back(e.path());
    }
    std::sort(found.begin(), found.end());
    out.insert(out.end(), found.begin(), found.end());
  }
  return out;
}

}  // namespace mavis
