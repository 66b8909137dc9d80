#include "quality/synthetic.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace mavis {
namespace {

// Uniform [0, 1) from the raw engine output: std:: distributions differ between libraries.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : engine_(seed) {}
  double Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }

 private:
  std::mt19937_64 engine_;
};

// Sum of value-noise octaves with amplitude ∝ sqrt(wavelength) (flatter than 1/f, so fine
// texture keeps local contrast at pixel scale), unit variance, CV_32F.
cv::Mat FractalNoise(int width, int height, Rng& rng) {
  cv::Mat sum = cv::Mat::zeros(height, width, CV_32F);
  for (int cell = 2; cell <= std::max(width, height); cell *= 2) {
    const int gw = width / cell + 3, gh = height / cell + 3;
    cv::Mat grid(gh, gw, CV_32F);
    for (int i = 0; i < gh * gw; ++i) grid.at<float>(i) = static_cast<float>(rng.Uniform(-1, 1));
    cv::Mat up;
    cv::resize(grid, up, cv::Size(gw * cell, gh * cell), 0, 0, cv::INTER_CUBIC);
    sum += up(cv::Rect(cell, cell, width, height)) * std::sqrt(static_cast<float>(cell));
  }
  cv::Scalar mean, stddev;
  cv::meanStdDev(sum, mean, stddev);
  return (sum - mean[0]) / std::max(1e-6, stddev[0]);
}

}  // namespace

cv::Mat SyntheticTexture(int width, int height, std::uint64_t seed) {
  MAVIS_CHECK_INPUT(width > 0 && height > 0, "SyntheticTexture: size {}x{} is not positive", width, height);
  Rng rng(seed);
  cv::Mat image(height, width, CV_8UC3, cv::Scalar(128, 128, 128));
  // Dead leaves: shapes painted back to front, radii from a power law (scale invariance).
  const double r_min = 3, r_max = 0.25 * std::max(width, height);
  const int shapes = static_cast<int>(60 + 6e-3 * width * height);
  for (int i = 0; i < shapes; ++i) {
    const double u = rng.Uniform();
    const double r = r_min * r_max / (r_max - u * (r_max - r_min));  // density ∝ 1/r²
    const cv::Point2d c(rng.Uniform(-r, width + r), rng.Uniform(-r, height + r));
    const double base = rng.Uniform(20, 235);
    const cv::Scalar colour(std::clamp(base + rng.Uniform(-30, 30), 0.0, 255.0),
                            std::clamp(base + rng.Uniform(-30, 30), 0.0, 255.0),
                            std::clamp(base + rng.Uniform(-30, 30), 0.0, 255.0));
    constexpr int kShift = 4;  // sub-pixel coordinates for anti-aliased edges
    const cv::Point cs(static_cast<int>(c.x * 16), static_cast<int>(c.y * 16));
    if (rng.Uniform() < 0.5) {
      cv::circle(image, cs, static_cast<int>(r * 16), colour, cv::FILLED, cv::LINE_AA, kShift);
    } else {
      const double angle = rng.Uniform(0, CV_PI), aspect = rng.Uniform(0.3, 1.0);
      std::vector<cv::Point> poly;
      for (int k = 0; k < 4; ++k) {
        const double a = angle + k * CV_PI / 2;
        const double s = (k % 2 == 0) ? r : r * aspect;
        poly.emplace_back(static_cast<int>((c.x + s * std::cos(a)) * 16), static_cast<int>((c.y + s * std::sin(a)) * 16));
      }
      cv::fillConvexPoly(image, poly, colour, cv::LINE_AA, kShift);
    }
  }
  // Surface texture (concrete-like) modulating the shapes, plus fine grain.
  const cv::Mat noise = FractalNoise(width, height, rng);
  cv::Mat f;
  image.convertTo(f, CV_32FC3);
  std::vector<cv::Mat> ch;
  cv::split(f, ch);
  for (cv::Mat& c : ch) c = c.mul(1.0f + 0.25f * noise);
  cv::merge(ch, f);
  f.convertTo(image, CV_8UC3);
  return image;
}

cv::Mat MotionBlur(const cv::Mat& image, double length_px, double angle_deg) {
  MAVIS_CHECK_INPUT(std::isfinite(length_px) && length_px >= 0, "MotionBlur: length {} px is invalid", length_px);
  if (length_px < 1e-6) return image.clone();
  const int half = static_cast<int>(std::ceil(length_px / 2)) + 1;
  const int size = 2 * half + 1;
  cv::Mat kernel = cv::Mat::zeros(size, size, CV_64F);
  // Dense samples along the segment, splatted bilinearly: exact for fractional lengths.
  const int samples = std::max(64, static_cast<int>(64 * length_px));
  const double ca = std::cos(angle_deg * CV_PI / 180), sa = std::sin(angle_deg * CV_PI / 180);
  for (int i = 0; i < samples; ++i) {
    const double t = ((i + 0.5) / samples - 0.5) * length_px;
    const double x = half + t * ca, y = half + t * sa;
    const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
    const double fx = x - x0, fy = y - y0;
    kernel.at<double>(y0, x0) += (1 - fx) * (1 - fy);
    kernel.at<double>(y0, x0 + 1) += fx * (1 - fy);
    kernel.at<double>(y0 + 1, x0) += (1 - fx) * fy;
    kernel.at<double>(y0 + 1, x0 + 1) += fx * fy;
  }
  kernel /= cv::sum(kernel)[0];
  cv::Mat out;
  cv::filter2D(image, out, -1, kernel, cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
  return out;
}

}  // namespace mavis
