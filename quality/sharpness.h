// Directional sharpness: a blur measure that, unlike NIQE, falls steadily with 1-D motion
// blur (the blur direction loses its fine detail, the other directions keep it).
#pragma once

#include <array>

#include <opencv2/core.hpp>

namespace mavis {

// Per direction (0°, 45°, 90°, 135°; x right, y down): mean squared grey-level difference
// one step apart after a Gaussian of `fine_sigma` px (fine detail; the small blur keeps
// sensor noise from passing as detail), and four steps apart after a Gaussian of 2 px (coarse
// structure). Their ratio is the fraction of detail at the finest scale: blur along a
// direction lowers it there, and scene contrast largely cancels out.
struct DirectionalSharpness {
  static constexpr std::array<int, 4> kDegrees = {0, 45, 90, 135};
  std::array<double, 4> fine{}, coarse{};
  double Ratio(int d) const { return coarse[d] > 0 ? fine[d] / coarse[d] : 0.0; }
  // RMS fine-scale gradient over all directions (grey levels per step): the "sharpness" column.
  double Rms() const;
};

// `image`: any 8/16-bit or float grey or BGR image (converted like NiqeGrey).
DirectionalSharpness MeasureSharpness(const cv::Mat& image, double fine_sigma = 0.7);

}  // namespace mavis
