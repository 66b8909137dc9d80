#include "quality/sharpness.h"

#include <cmath>

#include <opencv2/imgproc.hpp>

#include "quality/niqe.h"

namespace mavis {
namespace {

// Mean squared difference between pixels `step` apart along the four directions.
std::array<double, 4> DirectionalEnergy(const cv::Mat& g, int step) {
  const int rows = g.rows, cols = g.cols;
  double e[4] = {0, 0, 0, 0};
  long count = 0;
  for (int y = 0; y + step < rows; ++y) {
    const double* a = g.ptr<double>(y);
    const double* b = g.ptr<double>(y + step);
    double e0 = 0, e1 = 0, e2 = 0, e3 = 0;
    for (int x = step; x + step < cols; ++x) {
      const double d0 = a[x + step] - a[x], d1 = b[x + step] - a[x], d2 = b[x] - a[x], d3 = b[x - step] - a[x];
      e0 += d0 * d0;
      e1 += d1 * d1;
      e2 += d2 * d2;
      e3 += d3 * d3;
    }
    e[0] += e0;
    e[1] += e1;
    e[2] += e2;
    e[3] += e3;
    count += std::max(0, cols - 2 * step);
  }
  const double n = std::max(1.0, static_cast<double>(count));
  return {e[0] / n, e[1] / n, e[2] / n, e[3] / n};
}

}  // namespace

double DirectionalSharpness::Rms() const { return std::sqrt((fine[0] + fine[1] + fine[2] + fine[3]) / 4); }

DirectionalSharpness MeasureSharpness(const cv::Mat& image, double fine_sigma) {
  const cv::Mat grey = NiqeGrey(image);
  cv::Mat fine = grey, coarse;
  if (fine_sigma > 0) cv::GaussianBlur(grey, fine, cv::Size(), fine_sigma, fine_sigma, cv::BORDER_REFLECT);
  cv::GaussianBlur(grey, coarse, cv::Size(), 2.0, 2.0, cv::BORDER_REFLECT);
  DirectionalSharpness s;
  s.fine = DirectionalEnergy(fine, 1);
  s.coarse = DirectionalEnergy(coarse, 4);
  return s;
}

}  // namespace mavis
