#include "datasets/colmap.h"

#include <filesystem>
#include <random>
#include <sstream>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

fs::path TempDir(const std::string& name) {
  const fs::path dir = fs::path(testing::TempDir()) / ("colmap_test_" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

// A model with every supported camera model, observations and tracks, random full-precision numbers.
ColmapModel SampleModel() {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  ColmapModel m;
  const CameraModel models[] = {CameraModel::kSimplePinhole, CameraModel::kPinhole, CameraModel::kSimpleRadial,
                                CameraModel::kRadial, CameraModel::kOpenCV, CameraModel::kFullOpenCV};
  std::uint32_t id = 1;
  for (CameraModel cm : models) {
    Camera c{cm, 640, 480, {}};
    for (int k = 0; k < CameraModelNumParams(cm); ++k) c.params.push_back(k < 2 ? 500 + 10 * u(rng) : u(rng) * 0.1 + (k < 4 ? 320 : 0));
    m.cameras.push_back({id++, c});
  }
  for (std::uint32_t i = 0; i < 4; ++i) {
    ColmapImage im;
    im.id = 10 + i;
    im.cam_from_world = Rigid3d(Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)), Eigen::Vector3d(u(rng), u(rng), u(rng)));
    im.camera_id = 1 + i % 6;
    im.name = i == 3 ? "sub dir/image 3.jpg" : "img" + std::to_string(i) + ".png";
    if (i != 2) {  // image 12 has no observations: an empty POINTS2D line
      for (int k = 0; k < 3; ++k) {
        im.points2d.emplace_back(320 + 100 * u(rng), 240 + 100 * u(rng));
        im.point3d_ids.push_back(k == 1 ? -1 : 100 + k);
      }
    }
    m.images.push_back(im);
  }
  for (std::uint64_t k : {0, 2}) {
    ColmapPoint3D p;
    p.id = 100 + k;
    p.xyz = Eigen::Vector3d(u(rng), u(rng), 5 + u(rng));
    p.rgb = {static_cast<std::uint8_t>(k), 128, 255};
    p.error = 0.5 + u(rng) * 0.1;
    for (std::uint32_t image : {10u, 11u, 13u}) p.track.push_back({image, static_cast<std::uint32_t>(k)});
    m.points.push_back(p);
  }
  ColmapPoint3D lonely;  // a point without a track
  lonely.id = 7;
  lonely.xyz = Eigen::Vector3d(1, 2, 3);
  m.points.push_back(lonely);
  return m;
}

void ExpectSameModel(const ColmapModel& a, const ColmapModel& b) {
  ASSERT_EQ(a.cameras.size(), b.cameras.size());
  for (std::size_t i = 0; i < a.cameras.size(); ++i) {
    EXPECT_EQ(a.cameras[i].id, b.cameras[i].id);
    EXPECT_EQ(a.cameras[i].camera.model, b.cameras[i].camera.model);
    EXPECT_EQ(a.cameras[i].camera.params, b.cameras[i].camera.params);
  }
  ASSERT_EQ(a.images.size(), b.images.size());
  for (std::size_t i = 0; i < a.images.size(); ++i) {
    EXPECT_EQ(a.images[i].name, b.images[i].name);
    EXPECT_EQ(a.images[i].cam_from_world.rotation.coeffs(), b.images[i].cam_from_world.rotation.coeffs());
    EXPECT_EQ(a.images[i].cam_from_world.translation, b.images[i].cam_from_world.translation);
    EXPECT_EQ(a.images[i].points2d, b.images[i].points2d);
    EXPECT_EQ(a.images[i].point3d_ids, b.images[i].point3d_ids);
  }
  ASSERT_EQ(a.points.size(), b.points.size());
  for (std::size_t i = 0; i < a.points.size(); ++i) {
    EXPECT_EQ(a.points[i].xyz, b.points[i].xyz);
    EXPECT_EQ(a.points[i].rgb, b.points[i].rgb);
    EXPECT_EQ(a.points[i].error, b.points[i].error);
    EXPECT_EQ(a.points[i].track.size(), b.points[i].track.size());
  }
}

// The three files the way COLMAP's own writer spells them: std::ostream with precision(17)
// (or the stream default of 6 for COLMAP before 3.5), an independent formatter from ours.
struct ColmapStyleText {
  std::string cameras, images, points;
};
ColmapStyleText WriteLikeColmap(const ColmapModel& m, int precision, bool trailing) {
  ColmapStyleText out;
  std::ostringstream c, i, p;
  for (auto* s : {&c, &i, &p}) s->precision(precision);
  c << "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
    << "# Number of cameras: " << m.cameras.size() << '\n';
  for (const auto& cam : m.cameras) {
    c << cam.id << ' ' << CameraModelName(cam.camera.model) << ' ' << cam.camera.width << ' ' << cam.camera.height;
    for (double v : cam.camera.params) c << ' ' << v;
    c << '\n';
  }
  double obs = 0;
  for (const auto& im : m.images) {
    for (auto id : im.point3d_ids) obs += id != -1;
  }
  i << "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
    << "#   POINTS2D[] as (X, Y, POINT3D_ID)\n# Number of images: " << m.images.size()
    << ", mean observations per image: " << obs / m.images.size() << '\n';
  for (const auto& im : m.images) {
    const auto& q = im.cam_from_world.rotation;
    const auto& t = im.cam_from_world.translation;
    i << im.id << ' ' << q.w() << ' ' << q.x() << ' ' << q.y() << ' ' << q.z() << ' ' << t.x() << ' ' << t.y() << ' '
      << t.z() << ' ' << im.camera_id << ' ' << im.name << '\n';
    for (std::size_t k = 0; k < im.points2d.size(); ++k) {
      i << (k ? " " : "") << im.points2d[k].x() << ' ' << im.points2d[k].y() << ' ' << im.point3d_ids[k];
    }
    if (trailing && !im.points2d.empty()) i << ' ';
    i << '\n';
  }
  double track = 0;
  for (const auto& pt : m.points) track += pt.track.size();
  p << "# 3D point list with one line of data per point:\n"
    << "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
    << "# Number of points: " << m.points.size() << ", mean track length: " << track / m.points.size() << '\n';
  for (const auto& pt : m.points) {
    p << pt.id << ' ' << pt.xyz.x() << ' ' << pt.xyz.y() << ' ' << pt.xyz.z() << ' ' << int(pt.rgb[0]) << ' '
      << int(pt.rgb[1]) << ' ' << int(pt.rgb[2]) << ' ' << pt.error;
    for (const auto& e : pt.track) p << ' ' << e.image_id << ' ' << e.point2d_idx;
    if (trailing && pt.track.empty()) p << ' ';
    p << '\n';
  }
  out.cameras = c.str();
  out.images = i.str();
  out.points = p.str();
  return out;
}

struct Style {
  int precision;
  bool trailing;
};
class ColmapWrittenText : public testing::TestWithParam<Style> {};

TEST_P(ColmapWrittenText, RewritesToTheSameBytes) {
  const Style style = GetParam();
  ColmapModel model = SampleModel();
  if (style.precision == 6) {
    // What an old COLMAP would have stored: every number rounded to 6 digits.
    const ColmapStyleText rounded = WriteLikeColmap(model, 6, false);
    const fs::path tmp = TempDir("rounded");
    WriteFileAtomic(tmp / "cameras.txt", rounded.cameras);
    WriteFileAtomic(tmp / "images.txt", rounded.images);
    WriteFileAtomic(tmp / "points3D.txt", rounded.points);
    model = ReadColmapText(tmp);
  }
  const ColmapStyleText text = WriteLikeColmap(model, style.precision, style.trailing);
  const fs::path dir = TempDir("colmap_written");
  WriteFileAtomic(dir / "cameras.txt", text.cameras);
  WriteFileAtomic(dir / "images.txt", text.images);
  WriteFileAtomic(dir / "points3D.txt", text.points);
  const ColmapModel back = ReadColmapModel(dir);
  EXPECT_EQ(back.text_style.precision, style.precision);
  EXPECT_EQ(FormatColmapCameras(back), text.cameras);
  EXPECT_EQ(FormatColmapImages(back), text.images);
  EXPECT_EQ(FormatColmapPoints3D(back), text.points);
  if (style.precision == 17) ExpectSameModel(back, model);
  const fs::path out = TempDir("colmap_rewritten");
  WriteColmapModel(out, back);
  EXPECT_EQ(ReadTextFile(out / "images.txt"), text.images);
}

INSTANTIATE_TEST_SUITE_P(Versions, ColmapWrittenText,
                         testing::Values(Style{17, false}, Style{17, true}, Style{6, false}));

TEST(Colmap, DocumentationExampleIsByteStable) {
  // The example of COLMAP's format documentation (6-digit numbers).
  const std::string cameras =
      "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
      "# Number of cameras: 3\n1 SIMPLE_PINHOLE 3072 2304 2559.81 1536 1152\n"
      "2 PINHOLE 3072 2304 2560.56 2560.56 1536 1152\n3 SIMPLE_RADIAL 3072 2304 2559.69 1536 1152 -0.0218531\n";
  const std::string images =
      "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
      "#   POINTS2D[] as (X, Y, POINT3D_ID)\n# Number of images: 2, mean observations per image: 1\n"
      "1 0.851773 0.0165051 0.503764 -0.142941 -0.737434 1.02973 3.74354 1 P1180141.JPG\n"
      "2362.39 248.498 7 1784.7 268.254 -1\n"
      "2 0.851773 0.0165051 0.503764 -0.142941 -0.737434 1.02973 3.74354 1 P1180142.JPG\n"
      "1190.83 663.957 7 1258.77 640.354 -1\n";
  const std::string points =
      "# 3D point list with one line of data per point:\n"
      "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
      "# Number of points: 1, mean track length: 2\n7 1.67241 0.292931 0.609726 115 121 122 1.33927 1 0 2 0\n";
  const fs::path dir = TempDir("docs") / "sparse" / "0";
  WriteFileAtomic(dir / "cameras.txt", cameras);
  WriteFileAtomic(dir / "images.txt", images);
  WriteFileAtomic(dir / "points3D.txt", points);
  EXPECT_EQ(FindColmapModel(dir.parent_path().parent_path()), dir);
  const ColmapModel model = ReadColmapModel(dir.parent_path().parent_path());
  ASSERT_EQ(model.images.size(), 2u);
  EXPECT_EQ(model.images[0].cam_from_world.translation.z(), 3.74354);
  EXPECT_EQ(model.cameras[2].camera.params.back(), -0.0218531);
  EXPECT_EQ(FormatColmapCameras(model), cameras);
  EXPECT_EQ(FormatColmapImages(model), images);
  EXPECT_EQ(FormatColmapPoints3D(model), points);
}

TEST(Colmap, BinaryRoundTripIsExactAndMatchesText) {
  const ColmapModel model = SampleModel();
  const fs::path bin = TempDir("bin");
  WriteColmapModel(bin, model, ColmapFormat::kBinary);
  ColmapFormat format;
  EXPECT_EQ(FindColmapModel(bin, &format), bin);
  EXPECT_EQ(format, ColmapFormat::kBinary);
  const ColmapModel back = ReadColmapModel(bin);
  ExpectSameModel(back, model);
  const fs::path again = TempDir("bin_again");
  WriteColmapModel(again, back, ColmapFormat::kBinary);
  for (const char* f : {"cameras.bin", "images.bin", "points3D.bin"}) {
    EXPECT_EQ(ReadTextFile(bin / f), ReadTextFile(again / f)) << f;
  }
  // Text -> binary -> text gives the same text.
  const fs::path text = TempDir("text");
  WriteColmapModel(text, back);
  const ColmapModel from_text = ReadColmapText(text);
  ExpectSameModel(from_text, model);
  EXPECT_EQ(FormatColmapImages(from_text), ReadTextFile(text / "images.txt"));
  EXPECT_EQ(FormatColmapPoints3D(from_text), ReadTextFile(text / "points3D.txt"));
}

TEST(Colmap, TruncatedBinaryIsOneClearErrorAtEveryLength) {
  const fs::path dir = TempDir("truncated");
  WriteColmapModel(dir, SampleModel(), ColmapFormat::kBinary);
  for (const char* name : {"cameras.bin", "images.bin", "points3D.bin"}) {
    const std::string full = ReadTextFile(dir / name);
    const fs::path cut = TempDir(std::string("cut_") + name);
    for (const char* other : {"cameras.bin", "images.bin", "points3D.bin"}) fs::copy_file(dir / other, cut / other);
    for (std::size_t n = 0; n < full.size(); n += 1 + n / 16) {
      WriteFileAtomic(cut / name, full.substr(0, n));
      try {
        ReadColmapBinary(cut);
        ADD_FAILURE() << name << " cut to " << n << " bytes was accepted";
      } catch (const InputError& e) {
        const std::string message = e.what();
        EXPECT_NE(message.find(name), std::string::npos) << message;
        EXPECT_EQ(message.find('\n'), std::string::npos);
      }
    }
    WriteFileAtomic(cut / name, full.substr(0, full.size() - 3));
    try {
      ReadColmapBinary(cut);
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos) << e.what();
    }
  }
}

TEST(Colmap, HugeCountDoesNotAllocate) {
  const fs::path dir = TempDir("huge");
  WriteColmapModel(dir, SampleModel(), ColmapFormat::kBinary);
  std::string images = ReadTextFile(dir / "images.bin");
  images[7] = 0x7f;  // count 2^62-ish
  WriteFileAtomic(dir / "images.bin", images);
  try {
    ReadColmapBinary(dir);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("announces"), std::string::npos) << e.what();
  }
}

std::string TextError(const std::string& cameras, const std::string& images, const std::string& points = "") {
  const fs::path dir = TempDir("bad_text");
  WriteFileAtomic(dir / "cameras.txt", cameras);
  WriteFileAtomic(dir / "images.txt", images);
  WriteFileAtomic(dir / "points3D.txt", points);
  try {
    ReadColmapModel(dir);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(Colmap, MalformedTextNamesFileLineAndField) {
  const std::string cam = "1 PINHOLE 10 10 5 5 5 5\n";
  const std::string image = "1 1 0 0 0 0 0 0 1 a.png\n1 2 -1\n";
  auto has = [](const std::string& message, const std::string& part) {
    return message.find(part) != std::string::npos ? testing::AssertionSuccess()
                                                   : testing::AssertionFailure() << message;
  };
  EXPECT_TRUE(has(TextError("1 PINHOLE 10 10 5 5 5\n", image), "cameras.txt:1: model PINHOLE takes 4 PARAMS, line has 3"));
  EXPECT_TRUE(has(TextError("1 FISHEYE 10 10 5\n", image), "cameras.txt:1: MODEL: unsupported camera model 'FISHEYE'"));
  EXPECT_TRUE(has(TextError(cam, "1 nan 0 0 0 0 0 0 1 a.png\n\n"), "images.txt:1: field Q is nan, must be finite"));
  EXPECT_TRUE(has(TextError(cam, "# c\n1 1 0 0 0 0 0 0 1 a.png\n"), "images.txt:2: image 1 has no POINTS2D line"));
  EXPECT_TRUE(has(TextError(cam, "1 1 0 0 0 0 0 0 2 a.png\n\n"), "image 1 'a.png': camera 2 does not exist"));
  EXPECT_TRUE(has(TextError(cam, "1 1 0 0 0 0 0 0 1 a.png\n1 2\n"), "images.txt:2: POINTS2D has 2 values"));
  EXPECT_TRUE(has(TextError(cam, "1 1 0 0 0 0 0 0 1 a.png\n1 2 5\n"), "2D point 0 refers to point3D 5, which does not exist"));
  EXPECT_TRUE(has(TextError(cam, "1 1 0 0 0\n"), "images.txt:1: missing field T"));
  EXPECT_TRUE(has(TextError(cam, image, "1 0 0 0 1 2 3 0.5 1\n"), "points3D.txt:1: TRACK has 1 values"));
  EXPECT_TRUE(has(TextError(cam, image, "1 0 0 0 1 2 300 0.5\n"), "points3D.txt:1: colour 300 is outside 0..255"));
  EXPECT_TRUE(has(TextError(cam, image, "1 0 0 0 1 2 3 0.5 9 0\n"), "point3D 1 track refers to image 9"));
  EXPECT_TRUE(has(TextError(cam, image, "1 0 0 0 1 2 3 0.5 1 4\n"), "track refers to 2D point 4 of image 1, which has 1"));
  EXPECT_TRUE(has(TextError(cam, image, "x 0 0 0 1 2 3 0.5\n"), "points3D.txt:1: field POINT3D_ID 'x' is not a valid integer"));
  EXPECT_TRUE(has(TextError(cam, image), ""));  // the valid model reads
  EXPECT_EQ(TextError(cam, image), "");
  EXPECT_TRUE(has([] {
    try {
      ReadColmapModel(TempDir("empty"));
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string();
  }(), "no COLMAP model"));
}

}  // namespace
}  // namespace mavis
