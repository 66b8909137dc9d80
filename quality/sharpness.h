// Directional sharpness: a blur measure that, unlike NIQE, falls steadily with 1-D motion
// blur (the blur direction loses its fine detail, the other directions keep it).
#pragma once

#include <array>
#include <vector>

#include <opencv2/core.hpp>

namespace mavis {

// Per direction (0°, 45°, 90°, 135°; x right, y down) and per tile of a grid over the frame:
// mean squared grey-level difference one step apart after a Gaussian of `fine_sigma` px (fine
// detail; the small blur keeps sensor noise from passing as detail), and four steps apart after
// a Gaussian of 2 px (coarse structure). Their ratio is the fraction of detail at the finest
// scale: blur along a direction lowers it there, and scene contrast largely cancels out. Tiles,
// because parallax blurs only part of a frame (the background of an orbit, not its target).
struct DirectionalSharpness {
  static constexpr std::array<int, 4> kDegrees = {0, 45, 90, 135};
  int tiles_x = 1, tiles_y = 1;
  std::vector<std::array<double, 4>> fine, coarse;  // per tile, row-major
  int NumTiles() const { return tiles_x * tiles_y; }
  double Ratio(int tile, int d) const { return coarse[tile][d] > 0 ? fine[tile][d] / coarse[tile][d] : 0.0; }
  // RMS fine-scale gradient over the frame and all directions (grey levels per step): the
  // "sharpness" column.
  double Rms() const;
};

// `image`: any 8/16-bit or float grey or BGR image (converted like NiqeGrey); a grid of
// `tiles_x` × `tiles_y` equal tiles.
DirectionalSharpness MeasureSharpness(const cv::Mat& image, double fine_sigma = 0.7, int tiles_x = 1, int tiles_y = 1);

}  // namespace mavis
