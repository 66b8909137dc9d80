// libpng / libjpeg decoders with error handlers that do not print: ReadImageChecked (core/image.h).
#include "core/image.h"

#include <csetjmp>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include <jpeglib.h>
#include <jerror.h>
#include <png.h>
#include <zlib.h>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {

bool StartsWith(const std::string& bytes, const char* magic, std::size_t n) {
  return bytes.size() >= n && std::memcmp(bytes.data(), magic, n) == 0;
}

// Every chunk's length and CRC up to IEND: the simplified API below stops after the image
// data, and OpenCV's decoder then prints "libpng error: IEND: CRC error" for a damaged tail.
// `colour_managed`: a gAMA, cHRM, sRGB, iCCP or sBIT chunk is present.
std::string PngChunkProblem(const std::string& bytes, bool* colour_managed) {
  std::size_t pos = 8;
  while (true) {
    if (bytes.size() - pos < 12) return "truncated before IEND";
    const auto* p = reinterpret_cast<const unsigned char*>(bytes.data() + pos);
    const std::uint32_t length = (std::uint32_t(p[0]) << 24) | (p[1] << 16) | (p[2] << 8) | p[3];
    if (length > bytes.size() - pos - 12) return "a chunk runs past the end of the file";
    const std::uint32_t stored = (std::uint32_t(p[8 + length]) << 24) | (p[9 + length] << 16) |
                                 (p[10 + length] << 8) | p[11 + length];
    const std::string type(bytes.data() + pos + 4, 4);
    if (crc32(crc32(0, nullptr, 0), p + 4, length + 4) != stored) return type + ": CRC error";
    if (type == "IEND") return {};
    if (type == "gAMA" || type == "cHRM" || type == "sRGB" || type == "iCCP" || type == "sBIT") *colour_managed = true;
    pos += 12 + std::size_t(length);
  }
}

// Decodes all of a PNG with libpng's simplified API, whose handlers keep messages in the
// png_image instead of printing them. Returns libpng's error, "" when the file decodes. With
// `pixels`, an 8-bit RGB or grey file without palette, alpha or colour-management chunks (for
// which the simplified API would convert what OpenCV leaves alone) is decoded into it as
// OpenCV's IMREAD_UNCHANGED would (BGR or grey), so the file is decoded once; others leave it empty.
std::string PngProblem(const std::string& bytes, cv::Mat* pixels) {
  bool colour_managed = false;
  if (std::string chunks = PngChunkProblem(bytes, &colour_managed); !chunks.empty()) return chunks;
  png_image image;
  std::memset(&image, 0, sizeof(image));
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_memory(&image, bytes.data(), bytes.size())) {
    const std::string message = image.message;
    png_image_free(&image);
    return message.empty() ? "unreadable PNG header" : message;
  }
  const bool plain = image.format == PNG_FORMAT_RGB || image.format == PNG_FORMAT_GRAY;
  image.format &= ~PNG_FORMAT_FLAG_COLORMAP;  // palette images expand to their colours
  // A header may claim any size: no buffer beyond what OpenCV would decode (CV_IO_MAX_IMAGE_PIXELS).
  constexpr std::uint64_t kMaxPixels = std::uint64_t(1) << 30;
  if (std::uint64_t(image.width) * image.height > kMaxPixels) {
    png_image_free(&image);
    return fmt::format("{}x{} pixels, more than {} are not decoded", image.width, image.height, kMaxPixels);
  }
  std::vector<unsigned char> scratch;
  unsigned char* buffer = nullptr;
  if (pixels && plain && !colour_managed) {
    const bool grey = image.format == PNG_FORMAT_GRAY;
    if (!grey) image.format = PNG_FORMAT_BGR;
    pixels->create(static_cast<int>(image.height), static_cast<int>(image.width), grey ? CV_8UC1 : CV_8UC3);
    buffer = pixels->data;
  } else {
    scratch.resize(PNG_IMAGE_SIZE(image));
    buffer = scratch.data();
  }
  if (!png_image_finish_read(&image, nullptr, buffer, 0, nullptr) || PNG_IMAGE_FAILED(image)) {
    const std::string message = image.message;
    png_image_free(&image);
    if (pixels) pixels->release();
    return message.empty() ? "corrupt PNG data" : message;
  }
  png_image_free(&image);
  return {};
}

// libjpeg reports errors through error_exit (we jump out) and warnings through emit_message;
// neither prints. The warnings that mean missing or patched-up pixel data count as errors.
struct JpegErrors {
  jpeg_error_mgr manager;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX] = {};
};

void JpegErrorExit(j_common_ptr cinfo) {
  auto* errors = reinterpret_cast<JpegErrors*>(cinfo->err);
  cinfo->err->format_message(cinfo, errors->message);
  std::longjmp(errors->jump, 1);
}

void JpegEmitMessage(j_common_ptr cinfo, int level) {
  if (level >= 0) return;  // trace messages
  auto* errors = reinterpret_cast<JpegErrors*>(cinfo->err);
  const int code = cinfo->err->msg_code;
  const bool corrupt = code == JWRN_JPEG_EOF || code == JWRN_HIT_MARKER || code == JWRN_HUFF_BAD_CODE ||
                       code == JWRN_ARITH_BAD_CODE || code == JWRN_MUST_RESYNC || code == JWRN_EXTRANEOUS_DATA ||
                       code == JWRN_BOGUS_PROGRESSION || code == JWRN_TOO_MUCH_DATA;
  if (corrupt && errors->message[0] == '\0') cinfo->err->format_message(cinfo, errors->message);
  ++cinfo->err->num_warnings;
}

void JpegSilent(j_common_ptr) {}

// Decodes all of a JPEG; returns libjpeg's error or first corrupt-data warning, "" when clean.
// With `pixels`, a colour or grey file of at most 2^26 pixels is decoded into it as OpenCV's
// IMREAD_UNCHANGED would (BGR or grey, libjpeg's defaults, as OpenCV's decoder sets them), so
// the file is decoded once; otherwise (CMYK, larger) it is left empty. Larger images are still
// checked row by row, so a header claiming a huge size allocates nothing before the data fails.
std::string JpegProblem(const std::string& bytes, cv::Mat* pixels) {
  jpeg_decompress_struct cinfo;
  JpegErrors errors;
  cinfo.err = jpeg_std_error(&errors.manager);
  errors.manager.error_exit = JpegErrorExit;
  errors.manager.emit_message = JpegEmitMessage;
  errors.manager.output_message = JpegSilent;
  // No object with a destructor lives between setjmp and a longjmp: the rows are libjpeg's or
  // point into the caller's `pixels`.
  if (setjmp(errors.jump) != 0) {
    jpeg_destroy_decompress(&cinfo);
    if (pixels) pixels->release();
    return errors.message[0] != '\0' ? errors.message : "corrupt JPEG";
  }
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, reinterpret_cast<const unsigned char*>(bytes.data()), static_cast<unsigned long>(bytes.size()));
  jpeg_read_header(&cinfo, TRUE);
  constexpr std::uint64_t kMaxDecodedPixels = std::uint64_t(1) << 26;
  const bool grey = cinfo.jpeg_color_space == JCS_GRAYSCALE;
  const bool into = pixels && (grey || cinfo.jpeg_color_space == JCS_YCbCr || cinfo.jpeg_color_space == JCS_RGB) &&
                    std::uint64_t(cinfo.image_width) * cinfo.image_height <= kMaxDecodedPixels;
  if (into) cinfo.out_color_space = grey ? JCS_GRAYSCALE : JCS_EXT_BGR;
  jpeg_start_decompress(&cinfo);
  if (into) {
    pixels->create(static_cast<int>(cinfo.output_height), static_cast<int>(cinfo.output_width),
                   CV_8UC(cinfo.output_components));
    while (cinfo.output_scanline < cinfo.output_height) {
      JSAMPROW row = pixels->ptr<unsigned char>(static_cast<int>(cinfo.output_scanline));
      jpeg_read_scanlines(&cinfo, &row, 1);
    }
  } else {
    JSAMPARRAY rows = (*cinfo.mem->alloc_sarray)(reinterpret_cast<j_common_ptr>(&cinfo), JPOOL_IMAGE,
                                                 cinfo.output_width * cinfo.output_components, 1);
    while (cinfo.output_scanline < cinfo.output_height) jpeg_read_scanlines(&cinfo, rows, 1);
  }
  jpeg_finish_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
  if (errors.message[0] != '\0' && pixels) pixels->release();
  return errors.message;
}

}  // namespace

cv::Mat ReadImageChecked(const std::filesystem::path& path, int flags) {
  MAVIS_CHECK_INPUT(std::filesystem::is_regular_file(path), "{}: no such image file", path.string());
  const std::string bytes = ReadTextFile(path);
  MAVIS_CHECK_INPUT(!bytes.empty(), "{}: empty file, not an image", path.string());
  if (StartsWith(bytes, "\x89PNG\r\n\x1a\n", 8)) {
    cv::Mat pixels;
    const std::string problem = PngProblem(bytes, flags == cv::IMREAD_UNCHANGED ? &pixels : nullptr);
    MAVIS_CHECK_INPUT(problem.empty(), "{}: corrupt PNG ({})", path.string(), problem);
    if (!pixels.empty()) return pixels;  // decoded once
  } else if (StartsWith(bytes, "\xff\xd8\xff", 3)) {
    cv::Mat pixels;
    const std::string problem = JpegProblem(bytes, flags == cv::IMREAD_UNCHANGED ? &pixels : nullptr);
    MAVIS_CHECK_INPUT(problem.empty(), "{}: corrupt JPEG ({})", path.string(), problem);
    if (!pixels.empty()) return pixels;  // decoded once; other flags (EXIF orientation, ...) go to OpenCV
  }
  cv::Mat image;
  try {
    image = cv::imdecode(cv::_InputArray(reinterpret_cast<const uchar*>(bytes.data()), int(bytes.size())),
                         flags);
  } catch (const cv::Exception& e) {
    // OpenCV asserts on what a header claims (too large) and on decoder failures: the file's fault.
    ThrowInput("{}: cannot decode image (too large or corrupt): OpenCV: {}", path.string(), e.err);
  }
  MAVIS_CHECK_INPUT(!image.empty(), "{}: not a readable image (truncated or unsupported format)", path.string());
  return image;
}

}  // namespace mavis
