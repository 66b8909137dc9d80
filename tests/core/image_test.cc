#include "core/image.h"

#include <cstdint>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

std::uint32_t Crc32(const std::string& bytes) {
  std::uint32_t crc = 0xffffffffu;
  for (unsigned char c : bytes) {
    crc ^= c;
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}

std::string BigEndian(std::uint32_t v) {
  return {static_cast<char>(v >> 24), static_cast<char>(v >> 16), static_cast<char>(v >> 8), static_cast<char>(v)};
}

// One PNG chunk: length, type, data, CRC of type and data.
std::string Chunk(const std::string& type, const std::string& data) {
  return BigEndian(static_cast<std::uint32_t>(data.size())) + type + data + BigEndian(Crc32(type + data));
}

// A well-formed PNG header claiming width x height RGB, with a token IDAT so libpng's header
// read succeeds and the decoder gets to the size.
std::string PngClaiming(std::uint32_t width, std::uint32_t height) {
  const std::string ihdr = BigEndian(width) + BigEndian(height) + std::string("\x08\x02\x00\x00\x00", 5);
  const std::string empty_zlib("\x78\x9c\x03\x00\x00\x00\x00\x01", 8);
  return std::string("\x89PNG\r\n\x1a\n", 8) + Chunk("IHDR", ihdr) + Chunk("IDAT", empty_zlib) + Chunk("IEND", "");
}

std::string ErrorOf(const fs::path& path) {
  try {
    ReadImage(path);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(Image, CrcMatchesPng) {
  // The IEND chunk's CRC every PNG ends with.
  EXPECT_EQ(Chunk("IEND", ""), std::string("\0\0\0\0IEND\xae\x42\x60\x82", 12));
}

TEST(Image, HeaderClaimingHugeSizeIsAnInputError) {
  // OpenCV's pixel limit (CV_IO_MAX_IMAGE_PIXELS) threw cv::Exception: exit code 1, not 2.
  const fs::path path = fs::path(testing::TempDir()) / "image_huge.png";
  WriteFileAtomic(path, PngClaiming(100000, 100000));
  const std::string message = ErrorOf(path);
  EXPECT_EQ(message.rfind(path.string() + ": cannot decode image (too large or corrupt)", 0), 0u) << message;
  EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  fs::remove(path);
}

TEST(Image, UndecodableFilesAreInputErrors) {
  const fs::path dir = fs::path(testing::TempDir()) / "image_bad";
  fs::create_directories(dir);
  WriteFileAtomic(dir / "garbage.png", "not a png at all");
  EXPECT_NE(ErrorOf(dir / "garbage.png").find("garbage.png: not a readable image"), std::string::npos);
  // A plausible size but no pixel data.
  WriteFileAtomic(dir / "empty.png", PngClaiming(8, 6));
  EXPECT_NE(ErrorOf(dir / "empty.png").find("empty.png: "), std::string::npos) << ErrorOf(dir / "empty.png");
  EXPECT_NE(ErrorOf(dir / "missing.png").find("missing.png: no such image file"), std::string::npos);
  // And a real image still reads.
  WriteImage(dir / "ok.png", cv::Mat(6, 8, CV_8UC3, cv::Scalar(1, 2, 3)));
  EXPECT_EQ(ReadImage(dir / "ok.png").size(), cv::Size(8, 6));
  fs::remove_all(dir);
}

// ReadImageChecked decodes JPEGs and plain PNGs once, itself: the pixels must be OpenCV's,
// bit for bit, and the other PNGs (16-bit, alpha, palette) still come out as OpenCV gives them.
TEST(Image, CheckedDecodeIsOpenCvsDecode) {
  const std::filesystem::path dir = std::filesystem::path(testing::TempDir()) / "image_checked_jpeg";
  std::filesystem::create_directories(dir);
  cv::Mat colour(97, 131, CV_8UC3);
  cv::randu(colour, 0, 255);
  cv::Mat grey(64, 48, CV_8UC1);
  cv::randu(grey, 0, 255);
  std::vector<std::filesystem::path> files = {dir / "colour.jpg", dir / "grey.jpg", dir / "colour.png",
                                              dir / "grey.png", dir / "wide.png", dir / "alpha.png"};
  ASSERT_TRUE(cv::imwrite(files[0].string(), colour, {cv::IMWRITE_JPEG_QUALITY, 90}));
  ASSERT_TRUE(cv::imwrite(files[1].string(), grey));
  ASSERT_TRUE(cv::imwrite(files[2].string(), colour));
  ASSERT_TRUE(cv::imwrite(files[3].string(), grey));
  cv::Mat wide, alpha;
  colour.convertTo(wide, CV_16UC3, 257.0);
  cv::cvtColor(colour, alpha, cv::COLOR_BGR2BGRA);
  ASSERT_TRUE(cv::imwrite(files[4].string(), wide));
  ASSERT_TRUE(cv::imwrite(files[5].string(), alpha));
  // Real photos too, when ../shared is beside the checkout.
  const std::filesystem::path shared(MAVIS_SHARED_DIR);
  for (const char* name : {"data/fox/images/0001.jpg", "data/fox/images/0115.jpg", "niqe/images/live_image1.png",
                           "niqe/images/tid2013_I03.png"})
    if (std::filesystem::exists(shared / name)) files.push_back(shared / name);
  for (const auto& file : files) {
    const cv::Mat ours = ReadImageChecked(file);
    const cv::Mat theirs = cv::imread(file.string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(ours.type(), theirs.type()) << file;
    ASSERT_EQ(ours.size(), theirs.size()) << file;
    EXPECT_EQ(cv::norm(ours, theirs, cv::NORM_INF), 0.0) << file;
  }
}

}  // namespace
}  // namespace mavis
