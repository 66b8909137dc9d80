#include "core/image.h"

#include <algorithm>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {

cv::Mat ReadImage(const std::filesystem::path& path, int flags) {
  MAVIS_CHECK_INPUT(std::filesystem::is_regular_file(path), "{}: no such image file", path.string());
  cv::Mat image;
  try {
    image = cv::imread(path.string(), flags);
  } catch (const cv::Exception& e) {
    // OpenCV asserts on what the header claims (e.g. more than CV_IO_MAX_IMAGE_PIXELS) and on
    // decoder failures; either way the file is at fault, not us.
    ThrowInput("{}: cannot decode image (too large or corrupt): OpenCV: {}", path.string(), e.err);
  }
  MAVIS_CHECK_INPUT(!image.empty(), "{}: not a readable image (truncated or unsupported format)", path.string());
  return image;
}

void WriteImage(const std::filesystem::path& path, const cv::Mat& image) {
  std::vector<uchar> bytes;
  MAVIS_CHECK_INPUT(cv::imencode(path.extension().string(), image, bytes), "{}: cannot encode image", path.string());
  WriteFileAtomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

bool IsImageFile(const std::filesystem::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  for (const char* e : {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".exr"}) {
    if (ext == e) return true;
  }
  return false;
}

}  // namespace mavis
