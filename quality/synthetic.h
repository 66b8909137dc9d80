// Deterministic sharp test imagery: textured "dead leaves" scenes and 1-D motion blur of known
// length, for the default NIQE model (when no renders exist), tests and benchmarks.
#pragma once

#include <cstdint>

#include <opencv2/core.hpp>

namespace mavis {

// 8-bit BGR scene of overlapping textured shapes with anti-aliased edges: natural-image-like
// statistics (occlusion edges at all scales, 1/f texture). Same seed, same pixels on every platform.
cv::Mat SyntheticTexture(int width, int height, std::uint64_t seed);

// `image` convolved with a line kernel of `length_px` (sub-pixel exact) at `angle_deg`
// (0 = along x), reflected border: the blur of a camera moving during the exposure.
cv::Mat MotionBlur(const cv::Mat& image, double length_px, double angle_deg);

}  // namespace mavis
