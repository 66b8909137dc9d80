#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/core/persistence.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/fs.h"
#include "core/image.h"
#include "quality/niqe.h"
#include "quality/synthetic.h"

namespace mavis {
namespace {

TEST(DefaultModel, IsBuiltInAndScoresSharpImagesLow) {
  const NiqeModel& model = DefaultNiqeModel();
  EXPECT_GT(model.cov.trace(), 0.0);
  const double sharp = NiqeScore(SyntheticTexture(640, 480, 9001), model);
  EXPECT_TRUE(std::isfinite(sharp));
  EXPECT_LT(sharp, 10.0);
}

// Runs `mavis ARGS > dir/out.csv 2> dir/err.txt`; returns the exit code.
int RunMavis(const std::string& args, const std::filesystem::path& dir) {
  const std::string cmd = std::string(MAVIS_BINARY) + " " + args + " > " + (dir / "out.csv").string() + " 2> " +
                          (dir / "err.txt").string();
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// `mavis niqe` with good and bad files (unreadable, truncated PNG and JPEG, 1x1, smaller than a
// block): every good file gets a row, every bad one exactly one warning line on stderr naming it
// (and no line of libpng's or libjpeg's own), exit code 0. With --strict, or when nothing could
// be scored, one error line and exit code 2. A model file of the wrong shape stops the command
// with a message naming the file and the field.
TEST(NiqeCli, ScoresTheGoodFilesAndReportsTheBad) {
  const std::filesystem::path mavis = MAVIS_BINARY;
  if (!std::filesystem::exists(mavis)) GTEST_SKIP() << mavis << " is not built";
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("mavis_niqe_cli_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir / "d");
  WriteImage(dir / "d" / "b.png", SyntheticTexture(300, 200, 1));
  WriteImage(dir / "d" / "a.png", SyntheticTexture(300, 200, 2));
  WriteImage(dir / "tiny.png", cv::Mat(1, 1, CV_8UC1, cv::Scalar(9)));
  WriteImage(dir / "small.png", SyntheticTexture(90, 200, 3));
  WriteFileAtomic(dir / "junk.png", "\x89PNG\r\n\x1a\nnot really");
  std::vector<uchar> png, jpg;
  cv::imencode(".png", SyntheticTexture(300, 200, 4), png);
  WriteFileAtomic(dir / "cut.png", std::string(png.begin(), png.begin() + png.size() / 2));
  cv::imencode(".jpg", SyntheticTexture(300, 200, 5), jpg);
  WriteFileAtomic(dir / "cut.jpg", std::string(jpg.begin(), jpg.begin() + jpg.size() / 2));
  const std::string bad[] = {"tiny.png", "small.png", "junk.png", "cut.png", "cut.jpg"};
  std::string args = "niqe";  // append, not "literal" + string: GCC 12 warns falsely (-Wrestrict) there
  for (const std::string& f : {std::string("d"), bad[0], bad[1], bad[2], bad[3], bad[4]}) args.append(" ").append((dir / f).string());
  EXPECT_EQ(RunMavis(args, dir), 0);
  std::string out = ReadTextFile(dir / "out.csv"), err = ReadTextFile(dir / "err.txt");
  EXPECT_EQ(out.substr(0, out.find('\n')), "path,niqe");
  EXPECT_LT(out.find("a.png"), out.find("b.png"));  // sorted
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 3);
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 5) << err;  // one line per bad file, nothing else
  for (const std::string& f : bad) {
    EXPECT_NE(err.find("mavis: warning: " + (dir / f).string() + ": "), std::string::npos) << f << ": " << err;
    EXPECT_EQ(out.find(f), std::string::npos) << f;
  }
  EXPECT_NE(err.find("cut.png: corrupt PNG"), std::string::npos) << err;
  EXPECT_NE(err.find("cut.jpg: corrupt JPEG (Premature end of JPEG file)"), std::string::npos) << err;
  EXPECT_EQ(err.find("libpng"), std::string::npos) << err;

  // --strict: the first bad file ends the command, one line, no CSV.
  EXPECT_EQ(RunMavis("niqe --strict " + (dir / "d").string() + " " + (dir / "cut.png").string(), dir), 2);
  out = ReadTextFile(dir / "out.csv"), err = ReadTextFile(dir / "err.txt");
  EXPECT_EQ(out, "");
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  EXPECT_NE(err.find("mavis: error: niqe --strict: " + (dir / "cut.png").string() + ": corrupt PNG"), std::string::npos) << err;

  // Nothing scorable: one error line, exit code 2.
  for (const std::string& only : {(dir / "cut.png").string(), (dir / "junk.png").string() + " " + (dir / "cut.jpg").string()}) {
    EXPECT_EQ(RunMavis("niqe " + only, dir), 2) << only;
    out = ReadTextFile(dir / "out.csv"), err = ReadTextFile(dir / "err.txt");
    EXPECT_EQ(out, "") << only;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
    EXPECT_EQ(err.rfind("mavis: error: ", 0), 0u) << err;
    EXPECT_EQ(err.find("libpng"), std::string::npos) << err;
  }

  // The help says what happens to a bad image.
  EXPECT_EQ(RunMavis("niqe --help", dir), 0);
  const std::string help = ReadTextFile(dir / "out.csv");
  EXPECT_NE(help.find("--strict"), std::string::npos) << help;
  EXPECT_NE(help.find("mavis: warning: PATH: REASON; no row"), std::string::npos) << help;

  cv::FileStorage fs((dir / "model.yml").string(), cv::FileStorage::WRITE);
  fs << "mu" << cv::Mat::zeros(1, 36, CV_64F) << "cov" << cv::Mat::eye(36, 35, CV_64F);
  fs.release();
  EXPECT_EQ(RunMavis("niqe --model " + (dir / "model.yml").string() + " " + (dir / "d").string(), dir), 2);
  const std::string model_err = ReadTextFile(dir / "err.txt");
  EXPECT_NE(model_err.find("model.yml"), std::string::npos) << model_err;
  EXPECT_NE(model_err.find("'cov' is 36x35"), std::string::npos) << model_err;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mavis
