// `mavis import` / `mavis export` as a user runs them: bad input gives exit code 2, one line
// on stderr and no output folder.
#include <sys/wait.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/fs.h"
#include "core/image.h"
#include "datasets/point_cloud.h"
#include "tests/datasets/formats_test_data.h"
#include "tests/datasets/s3dis_room.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using test::FreshDir;

struct CliResult {
  int exit_code = -1;
  std::string err;
};

CliResult Mavis(const std::string& args, const fs::path& work) {
  const fs::path err = work / "stderr.txt";
  const std::string command = std::string("'") + MAVIS_BINARY + "' --quiet " + args + " > /dev/null 2> '" + err.string() + "'";
  const int status = std::system(command.c_str());
  CliResult run;
  run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  run.err = fs::exists(err) ? ReadTextFile(err) : "";
  return run;
}

int Lines(const std::string& text) { return static_cast<int>(std::count(text.begin(), text.end(), '\n')); }

class FormatsCli : public testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(MAVIS_BINARY)) GTEST_SKIP() << MAVIS_BINARY << " is not built (target mavis_cli)";
    root_ = FreshDir("cli");
  }
  // Expects a clean failure: exit code 2, one line naming `part`, nothing at `out`.
  void ExpectBadInput(const std::string& args, const fs::path& out, const std::string& part) {
    const CliResult run = Mavis(args + " --out '" + out.string() + "'", root_);
    EXPECT_EQ(run.exit_code, 2) << args << "\n" << run.err;
    EXPECT_EQ(Lines(run.err), 1) << run.err;
    EXPECT_NE(run.err.find(part), std::string::npos) << run.err;
    EXPECT_FALSE(fs::exists(out)) << out;
  }
  fs::path root_;
};

TEST_F(FormatsCli, ImportCloudMakesALabelledCloudOfAnS3disRoomOrFailsInOneLine) {
  std::map<std::string, int> counts;
  const fs::path room = test::WriteS3disRoom(root_ / "s3dis", &counts);
  const fs::path pcd = root_ / "room.pcd";
  const CliResult run = Mavis("import-cloud --s3dis '" + room.string() + "' --out '" + pcd.string() + "'", root_);
  ASSERT_EQ(run.exit_code, 0) << run.err;
  const LabelledCloud cloud = ReadCloud(pcd);
  EXPECT_EQ(cloud.size(), cloud.label.size());
  EXPECT_EQ(cloud.size(), cloud.instance.size());
  EXPECT_EQ(std::count(cloud.label.begin(), cloud.label.end(), 1), counts["floor_1.txt"]);

  ExpectBadInput("import-cloud --s3dis '" + (root_ / "s3dis" / "Area_1").string() + "'", root_ / "a.ply",
                 "an S3DIS area, not a room");
  ExpectBadInput("import-cloud --s3dis '" + root_.string() + "'", root_ / "b.ply", "not an S3DIS room folder");
  ExpectBadInput("import-cloud --s3dis '" + room.string() + "'", root_ / "c.xyz", "unknown point cloud extension");
  std::ofstream(room / "Annotations" / "chair_2.txt") << "1 2 3 4 5 6\n1 2 3 4 5\n";
  ExpectBadInput("import-cloud --s3dis '" + room.string() + "'", root_ / "d.ply",
                 "chair_2.txt:2: expected six finite numbers 'x y z r g b', got '1 2 3 4 5'");
}

TEST_F(FormatsCli, ImportAndExportWork) {
  test::WriteColmapDataset(root_ / "colmap");
  CliResult run = Mavis("import --from colmap --in '" + (root_ / "colmap").string() + "' --out '" + (root_ / "log").string() + "'", root_);
  ASSERT_EQ(run.exit_code, 0) << run.err;
  EXPECT_TRUE(fs::is_regular_file(root_ / "log" / "capture.json"));
  run = Mavis("export --to nerfstudio --log '" + (root_ / "log").string() + "' --out '" + (root_ / "ns").string() + "'", root_);
  ASSERT_EQ(run.exit_code, 0) << run.err;
  EXPECT_TRUE(fs::is_regular_file(root_ / "ns" / "transforms.json"));
  // Exporting onto an existing folder is refused without --force.
  run = Mavis("export --to colmap --log '" + (root_ / "log").string() + "' --out '" + (root_ / "ns").string() + "'", root_);
  EXPECT_EQ(run.exit_code, 2);
  EXPECT_NE(run.err.find("already exists"), std::string::npos) << run.err;
}

TEST_F(FormatsCli, MalformedInputsExitTwoWithOneLineAndWriteNothing) {
  // TUM line with 7 fields.
  test::WriteImageDataset(root_ / "seven");
  std::string tum = ReadTextFile(root_ / "seven" / "poses.tum");
  WriteFileAtomic(root_ / "seven" / "poses.tum", tum.substr(0, tum.rfind(' ')) + "\n");
  ExpectBadInput("import --from images --in '" + (root_ / "seven").string() + "'", root_ / "out1", "expected 8 fields");

  // NaN pose.
  test::WriteImageDataset(root_ / "nan");
  tum = ReadTextFile(root_ / "nan" / "poses.tum");
  const std::size_t line2 = tum.find('\n', tum.find('\n') + 1) + 1;
  tum.replace(tum.find(' ', line2) + 1, tum.find(' ', tum.find(' ', line2) + 1) - tum.find(' ', line2) - 1, "nan");
  WriteFileAtomic(root_ / "nan" / "poses.tum", tum);
  ExpectBadInput("import --from images --in '" + (root_ / "nan").string() + "'", root_ / "out2", "field tx is nan");

  // JSON with a missing key.
  test::WriteNerfstudioDataset(root_ / "missing");
  std::string json = ReadTextFile(root_ / "missing" / "transforms.json");
  json.replace(json.find("\"fl_y\""), 6, "\"fl_q\"");
  WriteFileAtomic(root_ / "missing" / "transforms.json", json);
  ExpectBadInput("import --from nerfstudio --in '" + (root_ / "missing").string() + "'", root_ / "out3",
                 "frames[0]: missing key 'fl_y'");

  // Image path escaping the dataset folder.
  test::WriteNerfstudioDataset(root_ / "escape");
  json = ReadTextFile(root_ / "escape" / "transforms.json");
  json.replace(json.find("images/frame_0.png"), 18, "../escape/images/frame_0.png");
  WriteFileAtomic(root_ / "escape" / "transforms.json", json);
  ExpectBadInput("import --from nerfstudio --in '" + (root_ / "escape").string() + "'", root_ / "out4",
                 "escapes the dataset folder");

  // Truncated binary COLMAP model.
  test::WriteColmapDataset(root_ / "truncated", ColmapFormat::kBinary);
  const fs::path images_bin = root_ / "truncated" / "sparse" / "0" / "images.bin";
  const std::string bin = ReadTextFile(images_bin);
  WriteFileAtomic(images_bin, bin.substr(0, bin.size() / 2));
  ExpectBadInput("import --from colmap --in '" + (root_ / "truncated").string() + "'", root_ / "out5", "truncated");

  // A capture log whose frames.csv points outside the log.
  test::WriteColmapDataset(root_ / "colmap");
  ASSERT_EQ(Mavis("import --from colmap --in '" + (root_ / "colmap").string() + "' --out '" + (root_ / "log").string() + "'", root_).exit_code, 0);
  std::string csv = ReadTextFile(root_ / "log" / "frames.csv");
  csv.replace(csv.find("frames/img_1.png"), 16, "../../etc/passwd");
  WriteFileAtomic(root_ / "log" / "frames.csv", csv);
  ExpectBadInput("export --to colmap --log '" + (root_ / "log").string() + "'", root_ / "out6", "escapes the dataset folder");

  // Missing input folder, and an unknown format (a CLI11 usage error, also exit 2).
  ExpectBadInput("import --from colmap --in '" + (root_ / "nope").string() + "'", root_ / "out7", "no such folder");
  const CliResult run = Mavis("import --from blender --in x --out '" + (root_ / "out8").string() + "'", root_);
  EXPECT_EQ(run.exit_code, 2);
  EXPECT_FALSE(fs::exists(root_ / "out8"));
}

// The real-photo cases of issue 14, through the command a user runs.
TEST_F(FormatsCli, BadPhotoDatasetsExitTwoWithOneLineAndWriteNothing) {
  const auto dataset = [&](const std::string& name) {
    test::WriteNerfstudioDataset(root_ / name);
    return "import --from nerfstudio --in '" + (root_ / name).string() + "'";
  };
  // A frame whose image is absent: a warning naming it without --strict, an error with it.
  std::string args = dataset("absent");
  fs::remove(root_ / "absent" / "images" / "frame_1.png");
  ExpectBadInput(args + " --strict", root_ / "out1", "1 of 3 frames have no image file: images/frame_1.png");
  CliResult run = Mavis(args + " --out '" + (root_ / "partial").string() + "'", root_);
  EXPECT_EQ(run.exit_code, 0) << run.err;
  EXPECT_NE(run.err.find("left out: images/frame_1.png"), std::string::npos) << run.err;
  EXPECT_NE(ReadTextFile(root_ / "partial" / "frames.csv").find("frame_2.png"), std::string::npos);

  // A corrupt JPEG (cut in half).
  args = dataset("corrupt");
  std::vector<uchar> jpeg;
  cv::imencode(".jpg", cv::Mat(6, 8, CV_8UC3, cv::Scalar(20, 120, 220)), jpeg);
  WriteFileAtomic(root_ / "corrupt" / "images" / "frame_1.png", std::string(reinterpret_cast<char*>(jpeg.data()), jpeg.size() / 2));
  ExpectBadInput(args, root_ / "out2", "frame_1.png: corrupt JPEG");

  // Images of two sizes.
  args = dataset("sizes");
  WriteImage(root_ / "sizes" / "images" / "frame_2.png", test::TestImage(2, 16, 12));
  ExpectBadInput(args, root_ / "out3", "the images have 2 sizes, 8x6 (2 frames: images/frame_0.png, images/frame_1.png); 16x12 (1 frame: images/frame_2.png)");

  // A zero and a negative focal length.
  for (const char* focal : {"0", "-7.5"}) {
    args = dataset("focal");
    std::string json = ReadTextFile(root_ / "focal" / "transforms.json");
    const std::size_t at = json.find("\"fl_x\": ") + 8;
    json.replace(at, json.find(',', at) - at, focal);
    WriteFileAtomic(root_ / "focal" / "transforms.json", json);
    ExpectBadInput(args, root_ / "out4", "must be positive");
  }

  // An image that is a symbolic link out of the dataset folder.
  args = dataset("link");
  WriteImage(root_ / "elsewhere" / "secret.png", test::TestImage(5));
  fs::remove(root_ / "link" / "images" / "frame_0.png");
  fs::create_symlink(root_ / "elsewhere" / "secret.png", root_ / "link" / "images" / "frame_0.png");
  ExpectBadInput(args, root_ / "out5", "escapes the dataset folder");
}

}  // namespace
}  // namespace mavis
