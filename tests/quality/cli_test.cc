#include <cstdlib>
#include <filesystem>
#include <string>

#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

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

// `mavis niqe` with good and bad files: every good file gets a row, every bad one a line on
// stderr naming it, exit code 2.
TEST(NiqeCli, ScoresTheGoodFilesAndReportsTheBad) {
  const std::filesystem::path mavis = MAVIS_BINARY;
  if (!std::filesystem::exists(mavis)) GTEST_SKIP() << mavis << " is not built";
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("mavis_niqe_cli_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir / "d");
  WriteImage(dir / "d" / "b.png", SyntheticTexture(300, 200, 1));
  WriteImage(dir / "d" / "a.png", SyntheticTexture(300, 200, 2));
  WriteImage(dir / "tiny.png", cv::Mat(1, 1, CV_8UC1, cv::Scalar(9)));
  WriteFileAtomic(dir / "cut.png", "\x89PNG\r\n\x1a\nnot really");
  const std::string cmd = mavis.string() + " niqe " + (dir / "d").string() + " " + (dir / "tiny.png").string() + " " +
                          (dir / "cut.png").string() + " > " + (dir / "out.csv").string() + " 2> " +
                          (dir / "err.txt").string();
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 2);
  const std::string out = ReadTextFile(dir / "out.csv"), err = ReadTextFile(dir / "err.txt");
  EXPECT_EQ(out.substr(0, out.find('\n')), "path,niqe");
  EXPECT_LT(out.find("a.png"), out.find("b.png"));  // sorted
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 3);
  EXPECT_NE(err.find("tiny.png"), std::string::npos) << err;
  EXPECT_NE(err.find("cut.png"), std::string::npos) << err;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mavis
