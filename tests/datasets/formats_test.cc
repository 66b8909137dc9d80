// Import and export between capture logs, COLMAP, nerfstudio and image folders.
#include "datasets/import_export.h"

#include <cmath>
#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"
#include "tests/datasets/formats_test_data.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using test::FreshDir;

std::string Read(const fs::path& p) { return ReadTextFile(p); }

double PoseDiff(const Rigid3d& a, const Rigid3d& b) { return (a.ToMatrix() - b.ToMatrix()).cwiseAbs().maxCoeff(); }

// Round trips keep the distortion in the camera (the default import undistorts: ImportUndistorts).
ImportOptions AsIs() {
  ImportOptions o;
  o.undistort = false;
  return o;
}

void Import(const std::string& from, const fs::path& in, const fs::path& out, ImportOptions o = AsIs()) {
  o.from = from;
  o.in = in;
  ImportCaptureLog(o, out);
}

void Export(const std::string& to, const fs::path& log, const fs::path& out) {
  ExportOptions o;
  o.to = to;
  ExportCaptureLog(log, out, o);
}

void ExpectSameLogFiles(const fs::path& a, const fs::path& b) {
  for (const char* f : {"capture.json", "frames.csv", "poses.tum"}) EXPECT_EQ(Read(a / f), Read(b / f)) << f;
}

TEST(Formats, ColmapImportExportIsByteStable) {
  const fs::path root = FreshDir("colmap_rt");
  test::WriteColmapDataset(root / "colmap");
  const ColmapModel original = ReadColmapModel(root / "colmap");

  Import("colmap", root / "colmap", root / "log1");
  const CaptureLog log = ReadCaptureLog(root / "log1");
  EXPECT_EQ(log.source, "import:colmap");
  ASSERT_EQ(log.frames.size(), 3u);
  EXPECT_EQ(log.frames[0].image, "frames/img_0.png");
  EXPECT_EQ(log.frames[0].id, 2);  // COLMAP image 3 -> frame 2
  EXPECT_EQ(log.frames[1].timestamp, 0.1);
  EXPECT_TRUE(fs::is_regular_file(root / "log1" / "frames" / "img_2.png"));
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_LT(PoseDiff(log.frames[i].world_from_cam, original.images[i].cam_from_world.Inverse()), 1e-9);  // translations snap to 1e-9 m
  }
  ASSERT_EQ(log.sparse_points.size(), 2u);
  EXPECT_EQ(log.sparse_points[1].xyz, Eigen::Vector3d(-1.0 / 3, 1e-3, 4.5));

  Export("colmap", root / "log1", root / "colmap1");
  // The camera is written exactly as COLMAP wrote it; poses agree to rounding.
  EXPECT_EQ(Read(root / "colmap1" / "sparse" / "0" / "cameras.txt"), Read(root / "colmap" / "sparse" / "0" / "cameras.txt"));
  EXPECT_TRUE(fs::is_regular_file(root / "colmap1" / "images" / "img_1.png"));
  const ColmapModel exported = ReadColmapModel(root / "colmap1");
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(exported.images[i].id, original.images[i].id);
    EXPECT_EQ(exported.images[i].name, original.images[i].name);
    EXPECT_LT(PoseDiff(exported.images[i].cam_from_world, original.images[i].cam_from_world), 1e-8);
  }

  // A second import/export cycle reproduces every byte.
  Import("colmap", root / "colmap1", root / "log2");
  ExpectSameLogFiles(root / "log1", root / "log2");
  EXPECT_EQ(Read(root / "log1" / "sparse.ply"), Read(root / "log2" / "sparse.ply"));
  Export("colmap", root / "log2", root / "colmap2");
  for (const char* f : {"cameras.txt", "images.txt", "points3D.txt"}) {
    EXPECT_EQ(Read(root / "colmap1" / "sparse" / "0" / f), Read(root / "colmap2" / "sparse" / "0" / f)) << f;
  }
}

TEST(Formats, ColmapBinaryImports) {
  const fs::path root = FreshDir("colmap_bin");
  test::WriteColmapDataset(root / "colmap", ColmapFormat::kBinary);
  Import("colmap", root / "colmap", root / "log");
  EXPECT_EQ(ReadCaptureLog(root / "log").frames.size(), 3u);
}

TEST(Formats, NerfstudioImportExportIsByteStable) {
  const fs::path root = FreshDir("ns_rt");
  test::WriteNerfstudioDataset(root / "ns");
  const NerfstudioDataset original = ReadNerfstudio(root / "ns");

  Import("nerfstudio", root / "ns", root / "log1");
  const CaptureLog log = ReadCaptureLog(root / "log1");
  ASSERT_EQ(log.frames.size(), 3u);
  EXPECT_EQ(log.frames[2].image, "frames/frame_2.png");
  EXPECT_EQ(log.camera.params, original.frames[0].camera.params);
  for (std::size_t i = 0; i < 3; ++i) EXPECT_LT(PoseDiff(log.frames[i].world_from_cam, original.frames[i].world_from_cam), 1e-11);

  Export("nerfstudio", root / "log1", root / "ns1");
  const NerfstudioDataset exported = ReadNerfstudio(root / "ns1");
  ASSERT_EQ(exported.frames.size(), 3u);
  EXPECT_EQ(exported.frames[1].file_path, "images/frame_1.png");
  EXPECT_TRUE(fs::is_regular_file(root / "ns1" / exported.frames[1].file_path));
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_LT(PoseDiff(exported.frames[i].world_from_cam, original.frames[i].world_from_cam), 1e-11);
  }

  Import("nerfstudio", root / "ns1", root / "log2");
  Export("nerfstudio", root / "log2", root / "ns2");
  EXPECT_EQ(Read(root / "ns1" / "transforms.json"), Read(root / "ns2" / "transforms.json"));
  const CaptureLog log2 = ReadCaptureLog(root / "log2");
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(log2.frames[i].world_from_cam.rotation.coeffs(), log.frames[i].world_from_cam.rotation.coeffs());
    EXPECT_EQ(log2.frames[i].world_from_cam.translation, log.frames[i].world_from_cam.translation);
  }
}

TEST(Formats, ColmapToNerfstudioAndBackKeepsPoses) {
  const fs::path root = FreshDir("cross");
  test::WriteColmapDataset(root / "colmap");
  Import("colmap", root / "colmap", root / "log");
  Export("nerfstudio", root / "log", root / "ns");
  Import("nerfstudio", root / "ns", root / "log_ns");
  const CaptureLog a = ReadCaptureLog(root / "log"), b = ReadCaptureLog(root / "log_ns");
  ASSERT_EQ(a.frames.size(), b.frames.size());
  for (std::size_t i = 0; i < a.frames.size(); ++i) EXPECT_LT(PoseDiff(a.frames[i].world_from_cam, b.frames[i].world_from_cam), 1e-11);
  EXPECT_EQ(b.sparse_points.size(), 2u);  // through sparse_pc.ply
  EXPECT_EQ(a.camera.params, b.camera.params);
}

TEST(Formats, ImageFolderImport) {
  const fs::path root = FreshDir("images");
  test::WriteImageDataset(root / "in");
  Import("images", root / "in", root / "log");
  const CaptureLog log = ReadCaptureLog(root / "log");
  ASSERT_EQ(log.frames.size(), 3u);
  EXPECT_EQ(log.frames[1].timestamp, 100.5);
  EXPECT_EQ(log.frames[1].image, "frames/shot_1.png");
  EXPECT_EQ(log.camera.model, CameraModel::kPinhole);
  const auto poses = ReadTum(root / "in" / "poses.tum");
  EXPECT_EQ(log.frames[2].world_from_cam.translation, poses[2].pose.translation);

  ImportOptions o = AsIs();
  o.camera = "SIMPLE_RADIAL 8 6 7,4,3,0.01";
  o.poses = root / "in" / "poses.tum";
  Import("images", root / "in", root / "log_spec", o);
  EXPECT_EQ(ReadCaptureLog(root / "log_spec").camera.model, CameraModel::kSimpleRadial);
}

std::string ImportError(const std::string& from, const fs::path& in, const fs::path& out, ImportOptions o = AsIs()) {
  try {
    Import(from, in, out, o);
  } catch (const InputError& e) {
    EXPECT_FALSE(fs::exists(out)) << out;
    return e.what();
  }
  return "";
}

TEST(Formats, BadInputsWriteNothing) {
  const fs::path root = FreshDir("bad");
  auto has = [](const std::string& message, const std::string& part) {
    return message.find(part) != std::string::npos ? testing::AssertionSuccess()
                                                   : testing::AssertionFailure() << message;
  };
  test::WriteImageDataset(root / "img");
  std::string tum = Read(root / "img" / "poses.tum");
  WriteFileAtomic(root / "img" / "poses.tum", tum.substr(0, tum.rfind(' ')) + "\n");
  EXPECT_TRUE(has(ImportError("images", root / "img", root / "out"), "poses.tum:4: expected 8 fields"));
  WriteFileAtomic(root / "img" / "poses.tum", tum.substr(0, tum.find('\n', tum.find('\n') + 1)) + "\n");
  EXPECT_TRUE(has(ImportError("images", root / "img", root / "out"), "1 poses for 3 images"));
  WriteFileAtomic(root / "img" / "poses.tum", tum);
  ImportOptions spec = AsIs();
  spec.camera = "PINHOLE 8 6 7,7,4";
  EXPECT_TRUE(has(ImportError("images", root / "img", root / "out", spec), "--camera: model PINHOLE takes 4 parameters"));
  spec.camera = "PINHOLE 16 12 7,7,4,3";
  EXPECT_TRUE(has(ImportError("images", root / "img", root / "out", spec), "the images are 8x6 (after EXIF orientation) but the camera says 16x12"));

  test::WriteColmapDataset(root / "colmap");
  fs::remove(root / "colmap" / "images" / "img_1.png");
  ImportOptions strict = AsIs();
  strict.strict = true;
  EXPECT_TRUE(has(ImportError("colmap", root / "colmap", root / "out", strict),
                  "1 of 3 frames have no image file: img_1.png (without --strict they are left out)"));
  Import("colmap", root / "colmap", root / "partial");  // without --strict: the other two
  EXPECT_EQ(ReadCaptureLog(root / "partial").frames.size(), 2u);
  EXPECT_TRUE(has(ImportError("colmap", root / "img", root / "out"), "no COLMAP model"));

  test::WriteNerfstudioDataset(root / "ns");
  std::string json = Read(root / "ns" / "transforms.json");
  WriteFileAtomic(root / "ns" / "transforms.json",
                  json.replace(json.find("images/frame_1.png"), 18, "../../frame_1.png"));
  EXPECT_TRUE(has(ImportError("nerfstudio", root / "ns", root / "out"), "frames[1]: file_path: path '../../frame_1.png' escapes"));

  fs::create_directories(root / "full");
  WriteFileAtomic(root / "full" / "keep.txt", "user data");
  test::WriteImageDataset(root / "img2");
  try {
    Import("images", root / "img2", root / "full");
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_TRUE(has(e.what(), "already exists (pass --force to replace it)"));
  }
  EXPECT_TRUE(fs::is_regular_file(root / "full" / "keep.txt"));
  EXPECT_TRUE(has(ImportError("tum", root / "img2", root / "out"), "--from 'tum': must be colmap, nerfstudio or images"));
}

TEST(Formats, RepeatedPoseTimestampIsRefused) {
  // Before: the import wrote two frames at 100.5 s and the later one read back the earlier pose.
  const fs::path root = FreshDir("same_time");
  test::WriteImageDataset(root / "in");
  std::string tum = Read(root / "in" / "poses.tum");
  tum.replace(tum.find("\n101 "), 5, "\n100.5 ");
  WriteFileAtomic(root / "in" / "poses.tum", tum);
  const std::string message = ImportError("images", root / "in", root / "log");
  EXPECT_NE(message.find("poses.tum:4: timestamp 100.5 repeats the timestamp of line 3"), std::string::npos)
      << message;
}

// An image that is a symbolic link is followed: out of the dataset folder is an error (it was
// copied into the log), inside it is fine, copied or hard-linked.
class FormatsSymlinks : public testing::Test {
 protected:
  void SetUp() override {
    root_ = FreshDir("symlinks");
    WriteImage(root_ / "outside" / "secret.png", test::TestImage(7));
  }
  void ExpectEscape(const std::string& from, const fs::path& in) {
    const std::string message = ImportError(from, in, root_ / "out");
    EXPECT_NE(message.find("escapes the dataset folder"), std::string::npos) << message;
    EXPECT_NE(message.find((root_ / "outside" / "secret.png").string()), std::string::npos) << message;
  }
  void LinkOut(const fs::path& image) {
    fs::remove(image);
    fs::create_symlink(root_ / "outside" / "secret.png", image);
  }
  fs::path root_;
};

TEST_F(FormatsSymlinks, OutsideTheFolderIsRefused) {
  test::WriteImageDataset(root_ / "img");
  LinkOut(root_ / "img" / "shot_1.png");
  ExpectEscape("images", root_ / "img");

  test::WriteColmapDataset(root_ / "colmap");
  LinkOut(root_ / "colmap" / "images" / "img_1.png");
  ExpectEscape("colmap", root_ / "colmap");

  test::WriteNerfstudioDataset(root_ / "ns");
  LinkOut(root_ / "ns" / "images" / "frame_1.png");
  ExpectEscape("nerfstudio", root_ / "ns");
  // Also when the ".png" is added to an extension-less file_path (Blender style).
  std::string json = Read(root_ / "ns" / "transforms.json");
  WriteFileAtomic(root_ / "ns" / "transforms.json",
                  json.replace(json.find("images/frame_1.png"), 18, "images/frame_1"));
  ExpectEscape("nerfstudio", root_ / "ns");

  // A capture log whose frame is a link out cannot be read, so not exported either.
  test::WriteColmapDataset(root_ / "colmap2");
  Import("colmap", root_ / "colmap2", root_ / "log");
  LinkOut(root_ / "log" / "frames" / "img_1.png");
  ExportOptions o;
  o.to = "nerfstudio";
  EXPECT_THROW(ExportCaptureLog(root_ / "log", root_ / "exported", o), InputError);
  EXPECT_FALSE(fs::exists(root_ / "exported"));
}

TEST_F(FormatsSymlinks, InsideTheFolderIsImported) {
  test::WriteImageDataset(root_ / "img");
  fs::create_directories(root_ / "img" / "pool");
  fs::rename(root_ / "img" / "shot_1.png", root_ / "img" / "pool" / "shot_1.png");
  fs::create_symlink("pool/shot_1.png", root_ / "img" / "shot_1.png");
  for (bool link : {false, true}) {
    const fs::path out = root_ / (link ? "log_linked" : "log_copied");
    ImportOptions o;
    o.link_images = link;
    Import("images", root_ / "img", out, o);
    const CaptureLog log = ReadCaptureLog(out);
    ASSERT_EQ(log.frames.size(), 3u);
    EXPECT_EQ(Read(FrameImagePath(out, log.frames[1])), Read(root_ / "img" / "pool" / "shot_1.png")) << out;
    EXPECT_FALSE(fs::is_symlink(out / "frames" / "shot_1.png")) << out;
  }
}

TEST(Formats, PoseConversionsAreExactAfterOneImport) {
  // The property byte-stable round trips rest on, over many random poses and scales.
  std::mt19937 rng(31);
  std::normal_distribution<double> n;
  int colmap_mismatch = 0, nerfstudio_mismatch = 0;
  for (int i = 0; i < 5000; ++i) {
    const double scale = std::pow(10.0, i % 5 - 1);  // 0.1 m .. 1 km
    const Rigid3d source(Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)),
                         scale * Eigen::Vector3d(n(rng), n(rng), n(rng)));
    const Rigid3d imported = WorldFromColmapCam(source);
    const Rigid3d again = WorldFromColmapCam(ColmapCamFromWorld(imported));
    colmap_mismatch += !(again.rotation.coeffs() == imported.rotation.coeffs() && again.translation == imported.translation);
    const Rigid3d ns = PoseFromTransformMatrix(TransformMatrixFromPose(source), "pose");
    const Rigid3d ns_again = PoseFromTransformMatrix(TransformMatrixFromPose(ns), "pose");
    nerfstudio_mismatch += !(ns_again.rotation.coeffs() == ns.rotation.coeffs() && ns_again.translation == ns.translation);
  }
  EXPECT_EQ(colmap_mismatch, 0);
  EXPECT_EQ(nerfstudio_mismatch, 0);
}

TEST(Formats, CameraSpec) {
  const Camera c = ParseCameraSpec("OPENCV 640 480 500,501,320,240,-0.1,0.01,0,0", "--camera");
  EXPECT_EQ(c.model, CameraModel::kOpenCV);
  EXPECT_EQ(c.params.size(), 8u);
  EXPECT_EQ(c.fy(), 501);
  EXPECT_THROW(ParseCameraSpec("PINHOLE 640 480 500,x,320,240", "--camera"), InputError);
  EXPECT_THROW(ParseCameraSpec("PINHOLE 640", "--camera"), InputError);
  EXPECT_THROW(ParseCameraSpec("FISHEYE 640 480 1,2,3", "--camera"), InputError);
}

}  // namespace
}  // namespace mavis
