#include "quality/sharpness.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "quality/niqe.h"

namespace mavis {
namespace {

// Mean squared difference between pixels `step` apart along the four directions, per tile
// (a difference belongs to the tile of its first pixel).
std::vector<std::array<double, 4>> DirectionalEnergy(const cv::Mat& g, int step, int tiles_x, int tiles_y) {
  const int rows = g.rows, cols = g.cols;
  std::vector<std::array<double, 4>> sum(tiles_x * tiles_y, std::array<double, 4>{});
  std::vector<double> count(tiles_x * tiles_y, 0.0);
  for (int y = 0; y + step < rows; ++y) {
    const int ty = std::min(tiles_y - 1, y * tiles_y / rows);
    const double* a = g.ptr<double>(y);
    const double* b = g.ptr<double>(y + step);
    for (int tx = 0; tx < tiles_x; ++tx) {
      const int x0 = std::max(step, tx * cols / tiles_x), x1 = std::min(cols - step, (tx + 1) * cols / tiles_x);
      double e0 = 0, e1 = 0, e2 = 0, e3 = 0;
      for (int x = x0; x < x1; ++x) {
        const double d0 = a[x + step] - a[x], d1 = b[x + step] - a[x], d2 = b[x] - a[x], d3 = b[x - step] - a[x];
        e0 += d0 * d0;
        e1 += d1 * d1;
        e2 += d2 * d2;
        e3 += d3 * d3;
      }
      std::array<double, 4>& s = sum[ty * tiles_x + tx];
      s[0] += e0;
      s[1] += e1;
      s[2] += e2;
      s[3] += e3;
      count[ty * tiles_x + tx] += std::max(0, x1 - x0);
    }
  }
  for (std::size_t t = 0; t < sum.size(); ++t) {
    for (double& v : sum[t]) v /= std::max(1.0, count[t]);
  }
  return sum;
}

}  // namespace

double DirectionalSharpness::Rms() const {
  double e = 0;
  for (const auto& t : fine) e += t[0] + t[1] + t[2] + t[3];
  return fine.empty() ? 0.0 : std::sqrt(e / (4.0 * fine.size()));
}

DirectionalSharpness MeasureSharpness(const cv::Mat& image, double fine_sigma, int tiles_x, int tiles_y) {
  MAVIS_CHECK_INPUT(tiles_x >= 1 && tiles_y >= 1 && image.cols >= 16 * tiles_x && image.rows >= 16 * tiles_y,
                    "sharpness: a {}x{} image cannot hold {}x{} tiles of at least 16 px", image.cols, image.rows,
                    tiles_x, tiles_y);
  const cv::Mat grey = NiqeGrey(image);
  cv::Mat fine = grey, coarse;
  if (fine_sigma > 0) cv::GaussianBlur(grey, fine, cv::Size(), fine_sigma, fine_sigma, cv::BORDER_REFLECT);
  cv::GaussianBlur(grey, coarse, cv::Size(), 2.0, 2.0, cv::BORDER_REFLECT);
  DirectionalSharpness s;
  s.tiles_x = tiles_x;
  s.tiles_y = tiles_y;
  s.fine = DirectionalEnergy(fine, 1, tiles_x, tiles_y);
  s.coarse = DirectionalEnergy(coarse, 4, tiles_x, tiles_y);
  return s;
}

}  // namespace mavis
