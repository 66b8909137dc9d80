// Importing real photographs: undistortion against a synthetic lens, EXIF orientation, grayscale
// and 16-bit images, file-name order, missing and mixed-size images, pose perturbation.
#include <cmath>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "datasets/capture_log.h"
#include "datasets/import_export.h"
#include "datasets/nerfstudio.h"
#include "tests/datasets/formats_test_data.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using test::FreshDir;

// A smooth pattern with detail at every scale a lens bends visibly.
double Pattern(double x, double y) {
  return 128 + 60 * std::sin(x / 7.0) * std::cos(y / 5.0) + 40 * std::sin((x + 2 * y) / 23.0);
}

Rigid3d PoseAt(int i) { return Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0.1 * i, 0, 0)); }

// DIR/transforms.json with shared intrinsics `camera` and one frame per image name.
void WriteDataset(const fs::path& dir, const Camera& camera, const std::vector<std::string>& names) {
  NerfstudioDataset ds;
  for (std::size_t i = 0; i < names.size(); ++i) {
    NerfstudioFrame f;
    f.file_path = names[i];
    f.world_from_cam = PoseAt(static_cast<int>(i));
    f.camera = camera;
    ds.frames.push_back(f);
  }
  WriteNerfstudio(dir / "transforms.json", ds);
}

CaptureLog Import(const fs::path& in, const fs::path& out, ImportOptions o = {}) {
  o.from = "nerfstudio";
  o.in = in;
  ImportCaptureLog(o, out);
  return ReadCaptureLog(out);
}

std::string ImportError(const fs::path& in, const fs::path& out, ImportOptions o = {}) {
  try {
    Import(in, out, o);
  } catch (const InputError& e) {
    EXPECT_FALSE(fs::exists(out)) << out;
    return e.what();
  }
  ADD_FAILURE() << "no error";
  return "";
}

TEST(Import, UndistortsOnceIntoThePinholeCropOfTheTrueImage) {
  const fs::path root = FreshDir("undistort");
  const int w = 320, h = 240;
  const Camera lens = Camera::OpenCV(w, h, 250, 252, 161.3, 118.7, 0.10, -0.02, 0.001, -0.0015);
  // The photo through the lens: each distorted pixel sees the pattern where its ray lands on
  // the pinhole image plane of the same focal length.
  cv::Mat photo(h, w, CV_8UC3);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      // Pixel centres at (u + 0.5, v + 0.5), as COLMAP (docs/formats.md).
      const Eigen::Vector3d ray = lens.CamFromImg(Eigen::Vector2d(u + 0.5, v + 0.5));
      const double x = lens.fx() * ray.x() / ray.z() + lens.cx(), y = lens.fy() * ray.y() / ray.z() + lens.cy();
      photo.at<cv::Vec3b>(v, u) = cv::Vec3b::all(cv::saturate_cast<uchar>(Pattern(x, y)));
    }
  }
  fs::create_directories(root / "in" / "images");
  WriteImage(root / "in" / "images" / "a.png", photo);
  WriteImage(root / "in" / "images" / "b.png", photo);
  WriteDataset(root / "in", lens, {"images/a.png", "images/b.png"});

  const CaptureLog log = Import(root / "in", root / "log");
  EXPECT_EQ(log.camera.model, CameraModel::kPinhole);
  EXPECT_EQ(log.camera.fx(), lens.fx());
  EXPECT_EQ(log.camera.fy(), lens.fy());
  // Pincushion distortion (as fox's lens): the border bends inwards, so the valid region is
  // smaller than the photo (not much smaller). Barrel distortion would keep the full size.
  EXPECT_LT(log.camera.width, w);
  EXPECT_GT(log.camera.width, 0.8 * w);
  EXPECT_LT(log.camera.height, h);
  EXPECT_GT(log.camera.height, 0.8 * h);
  const double x0 = lens.cx() - log.camera.cx(), y0 = lens.cy() - log.camera.cy();
  EXPECT_EQ(x0, std::round(x0));
  EXPECT_EQ(y0, std::round(y0));
  ASSERT_EQ(log.provenance.at("undistorted_from"), CameraToJson(lens));
  EXPECT_EQ(log.frames[0].image, "frames/a.png");

  const cv::Mat image = ReadImage(FrameImagePath(root / "log", log.frames[0]));
  ASSERT_EQ(image.cols, log.camera.width);
  ASSERT_EQ(image.rows, log.camera.height);
  double error = 0, worst = 0;
  for (int v = 0; v < image.rows; ++v) {
    for (int u = 0; u < image.cols; ++u) {
      const double e = std::abs(image.at<cv::Vec3b>(v, u)[0] - Pattern(u + 0.5 + x0, v + 0.5 + y0));
      error += e;
      worst = std::max(worst, e);
    }
  }
  error /= image.total();
  // Two resamplings of an 8-bit pattern (the photo, then its undistortion): about a grey level.
  EXPECT_LT(error, 1.5);
  EXPECT_LT(worst, 12);

  // --no-undistort keeps the lens in the camera and the photo as it was.
  ImportOptions as_is;
  as_is.undistort = false;
  const CaptureLog kept = Import(root / "in", root / "log_as_is", as_is);
  EXPECT_EQ(kept.camera.params, lens.params);
  EXPECT_EQ(ReadTextFile(FrameImagePath(root / "log_as_is", kept.frames[0])), ReadTextFile(root / "in" / "images" / "a.png"));
}

// A JPEG of `image` with an EXIF APP1 segment holding only the orientation tag.
std::string JpegWithOrientation(const cv::Mat& image, int orientation) {
  std::vector<uchar> jpeg;
  cv::imencode(".jpg", image, jpeg, {cv::IMWRITE_JPEG_QUALITY, 100});
  const std::string tiff = std::string("II*\0\x08\0\0\0", 8) + std::string("\x01\0", 2) +  // one IFD entry
                           std::string("\x12\x01\x03\0\x01\0\0\0", 8) +                    // 0x0112 SHORT x1
                           std::string(1, static_cast<char>(orientation)) + std::string("\0\0\0", 3) +
                           std::string("\0\0\0\0", 4);  // no next IFD
  const std::string payload = std::string("Exif\0\0", 6) + tiff;
  const std::size_t length = payload.size() + 2;
  const std::string app1 = std::string("\xff\xe1", 2) + static_cast<char>(length >> 8) +
                           static_cast<char>(length & 0xff) + payload;
  std::string bytes(reinterpret_cast<const char*>(jpeg.data()), jpeg.size());
  return bytes.substr(0, 2) + app1 + bytes.substr(2);  // right after SOI
}

TEST(Import, ExifOrientationGrayscaleAnd16BitBecomeUprightBgr) {
  const fs::path root = FreshDir("exif");
  cv::Mat upright(8, 6, CV_8UC3);  // 6 wide, 8 high as a viewer shows it
  for (int v = 0; v < 8; ++v)
    for (int u = 0; u < 6; ++u) upright.at<cv::Vec3b>(v, u) = cv::Vec3b(40 * u, 30 * v, 128);
  cv::Mat stored;
  cv::rotate(upright, stored, cv::ROTATE_90_COUNTERCLOCKWISE);  // the sensor's 8 x 6 ...
  fs::create_directories(root / "in" / "images");
  WriteFileAtomic(root / "in" / "images" / "0.jpg", JpegWithOrientation(stored, 6));  // ... shown turned 90° clockwise
  cv::Mat gray, wide;
  cv::cvtColor(upright, gray, cv::COLOR_BGR2GRAY);
  gray.convertTo(wide, CV_16U, 257.0);
  WriteImage(root / "in" / "images" / "1.png", gray);
  WriteImage(root / "in" / "images" / "2.png", wide);
  WriteDataset(root / "in", Camera::Pinhole(6, 8, 5, 5, 3, 4), {"images/0.jpg", "images/1.png", "images/2.png"});

  const CaptureLog log = Import(root / "in", root / "log");
  ASSERT_EQ(log.frames.size(), 3u);
  EXPECT_EQ(log.frames[0].image, "frames/0.png");  // turned, so rewritten
  EXPECT_EQ(log.provenance.at("rewritten_images"), 3);
  for (const CaptureFrame& f : log.frames) {
    const cv::Mat m = ReadImage(FrameImagePath(root / "log", f));
    EXPECT_EQ(m.type(), CV_8UC3) << f.image;
    EXPECT_EQ(m.cols, 6) << f.image;
    EXPECT_EQ(m.rows, 8) << f.image;
  }
  // The JPEG came out upright (within JPEG's loss), the 16-bit one as its 8-bit grey.
  const cv::Mat turned = ReadImage(FrameImagePath(root / "log", log.frames[0]));
  EXPECT_LT(cv::norm(turned, upright, cv::NORM_L1) / upright.total() / 3, 8.0);
  const cv::Mat from16 = ReadImage(FrameImagePath(root / "log", log.frames[2]));
  cv::Mat grey_bgr;
  cv::cvtColor(gray, grey_bgr, cv::COLOR_GRAY2BGR);
  EXPECT_LE(cv::norm(from16, grey_bgr, cv::NORM_INF), 1.0);
}

TEST(Import, FramesFollowFileNamesWithNumbersAsNumbers) {
  const fs::path root = FreshDir("order");
  fs::create_directories(root / "in");
  const std::vector<std::string> names = {"f10.png", "f9.png", "f100.png", "f2.png"};
  for (std::size_t i = 0; i < names.size(); ++i) WriteImage(root / "in" / names[i], test::TestImage(int(i)));
  WriteDataset(root / "in", Camera::Pinhole(8, 6, 7, 7, 4, 3), names);
  const CaptureLog log = Import(root / "in", root / "log");
  ASSERT_EQ(log.frames.size(), 4u);
  const std::vector<std::string> expected = {"frames/f2.png", "frames/f9.png", "frames/f10.png", "frames/f100.png"};
  for (std::size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(log.frames[i].image, expected[i]);
    EXPECT_EQ(log.frames[i].id, static_cast<int>(i));
  }
  // Each keeps its own pose: f2.png was the dataset's frame 3.
  EXPECT_EQ(log.frames[0].world_from_cam.translation, PoseAt(3).translation);
  EXPECT_TRUE(NaturalLess("a2", "a10"));
  EXPECT_FALSE(NaturalLess("a10", "a2"));
  EXPECT_TRUE(NaturalLess("a1", "a01"));
  EXPECT_TRUE(NaturalLess("a", "a0"));
  EXPECT_FALSE(NaturalLess("b", "a9"));
}

TEST(Import, BadPhotosAreRefusedWithTheirNames) {
  const fs::path root = FreshDir("bad_photos");
  const Camera camera = Camera::Pinhole(8, 6, 7, 7, 4, 3);
  // Two sizes.
  fs::create_directories(root / "sizes");
  WriteImage(root / "sizes" / "a.png", test::TestImage(1));
  WriteImage(root / "sizes" / "b.png", test::TestImage(2, 6, 8));
  WriteDataset(root / "sizes", camera, {"a.png", "b.png"});
  std::string message = ImportError(root / "sizes", root / "out");
  EXPECT_NE(message.find("the images have 2 sizes, 6x8 (1 frame: b.png); 8x6 (1 frame: a.png)"), std::string::npos)
      << message;
  // A truncated JPEG.
  fs::create_directories(root / "cut");
  std::vector<uchar> jpeg;
  cv::imencode(".jpg", cv::Mat(48, 64, CV_8UC3, cv::Scalar(9, 99, 199)), jpeg);
  WriteFileAtomic(root / "cut" / "a.jpg", std::string(reinterpret_cast<const char*>(jpeg.data()), jpeg.size() / 2));
  WriteDataset(root / "cut", Camera::Pinhole(64, 48, 50, 50, 32, 24), {"a.jpg"});
  message = ImportError(root / "cut", root / "out");
  EXPECT_NE(message.find("a.jpg: corrupt JPEG"), std::string::npos) << message;
  // Every image absent.
  fs::create_directories(root / "none");
  WriteDataset(root / "none", camera, {"a.png", "b.png"});
  message = ImportError(root / "none", root / "out");
  EXPECT_NE(message.find("none of the 2 frames has its image file (a.png, b.png)"), std::string::npos) << message;
}

TEST(Import, PerturbationMovesEveryPoseByExactlyWhatWasAsked) {
  const fs::path root = FreshDir("perturb");
  fs::create_directories(root / "in");
  std::vector<std::string> names;
  for (int i = 0; i < 5; ++i) {
    names.push_back("f" + std::to_string(i) + ".png");
    WriteImage(root / "in" / names.back(), test::TestImage(i));
  }
  WriteDataset(root / "in", Camera::Pinhole(8, 6, 7, 7, 4, 3), names);
  ImportOptions o;
  o.perturb_radius_fraction = 0.02;
  o.perturb_deg = 1.0;
  o.seed = 7;
  const CaptureLog log = Import(root / "in", root / "log", o);
  // Camera positions 0, 0.1, ... 0.4 m along x: RMS radius sqrt(0.02) m.
  const double metres = 0.02 * std::sqrt(0.02);
  EXPECT_NEAR(log.provenance.at("perturbed").at("metres").get<double>(), metres, 1e-12);
  for (std::size_t i = 0; i < log.frames.size(); ++i) {
    const CaptureFrame& f = log.frames[i];
    ASSERT_TRUE(f.world_from_cam_gt.has_value());
    EXPECT_EQ(f.world_from_cam_gt->translation, PoseAt(static_cast<int>(i)).translation);
    EXPECT_NEAR((f.world_from_cam.translation - f.world_from_cam_gt->translation).norm(), metres, 1e-9);
    EXPECT_NEAR(f.world_from_cam.rotation.angularDistance(f.world_from_cam_gt->rotation) * 180 / M_PI, 1.0, 1e-6);
  }
  // Seeded: the same seed, the same poses.
  const CaptureLog again = Import(root / "in", root / "log2", o);
  EXPECT_EQ(again.frames[3].world_from_cam.translation, log.frames[3].world_from_cam.translation);
}

}  // namespace
}  // namespace mavis
