// Reading the images that are scored, with one clear error for a corrupt file and nothing else.
#pragma once

#include <filesystem>

#include <opencv2/core.hpp>

namespace mavis {

// Like ReadImage (core/image.h: as stored, 8- or 16-bit, BGR), but a PNG or JPEG file is first
// decoded with libpng's / libjpeg's error handlers replaced, so a corrupt one (bad chunk,
// truncated, or JPEG data libjpeg has to patch, e.g. "Premature end of JPEG file") throws an
// InputError naming the file and the codec's reason, and the codec libraries print nothing
// ("libpng error: ..." on stderr is what OpenCV's decoders would add). Benign codec warnings
// on a good file (an odd ICC profile) are ignored. The format is found by content, not extension.
cv::Mat ReadImageChecked(const std::filesystem::path& path);

}  // namespace mavis
