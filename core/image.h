// Image files through OpenCV, with errors that name the file and atomic writes.
#pragma once

#include <filesystem>

#include <opencv2/core.hpp>

namespace mavis {

// Reads as stored (8- or 16-bit, 1 or 3 channels, BGR); throws InputError naming the file when
// it is unreadable, corrupt or claims a size OpenCV refuses to decode.
cv::Mat ReadImage(const std::filesystem::path& path, int flags = -1 /* cv::IMREAD_UNCHANGED */);
// Like ReadImage, but a PNG or JPEG file is first decoded with libpng's / libjpeg's error
// handlers replaced, so a corrupt one (bad chunk, truncated, or JPEG data libjpeg has to patch,
// e.g. "Premature end of JPEG file") throws an InputError naming the file and the codec's
// reason, and the codec libraries print nothing. Benign warnings on a good file (an odd ICC
// profile) are ignored. The format is found by content, not extension. Costs a second decode:
// for files from outside (import, `mavis niqe`), not for a capture log's own frames.
cv::Mat ReadImageChecked(const std::filesystem::path& path, int flags = -1 /* cv::IMREAD_UNCHANGED */);
// Encodes by extension (.png, .jpg, .exr ...) and writes atomically.
void WriteImage(const std::filesystem::path& path, const cv::Mat& image);
bool IsImageFile(const std::filesystem::path& path);

}  // namespace mavis
