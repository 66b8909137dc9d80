// Image files through OpenCV, with errors that name the file and atomic writes.
#pragma once

#include <filesystem>

#include <opencv2/core.hpp>

namespace mavis {

// Reads as stored (8- or 16-bit, 1 or 3 channels, BGR); throws InputError naming the file when
// it is unreadable, corrupt or claims a size OpenCV refuses to decode.
cv::Mat ReadImage(const std::filesystem::path& path, int flags = -1 /* cv::IMREAD_UNCHANGED */);
// Encodes by extension (.png, .jpg, .exr ...) and writes atomically.
void WriteImage(const std::filesystem::path& path, const cv::Mat& image);
bool IsImageFile(const std::filesystem::path& path);

}  // namespace mavis
