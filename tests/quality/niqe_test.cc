#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "quality/niqe.h"
#include "quality/synthetic.h"

namespace mavis {
namespace {

const std::filesystem::path kShared = std::filesystem::path(MAVIS_SHARED_DIR) / "niqe";

struct Published {
  const char* image;
  double matlab;
  bool flat;
};
// REFERENCE.md, MATLAB LIVE release, and its "flat regions" column, except tid2013_I03: the
// table says "no", but 1.5 % of its scored pixels sit in constant 7×7 windows (measured by
// FlatFraction below), and niqe_ref.py misses MATLAB there by 1.4e-3 too, so it gets the
// flat-image bound (docs/quality.md).
constexpr Published kPublished[] = {
    {"live_image1.png", 5.0290, false}, {"live_image2.png", 17.8659, false}, {"live_image3.png", 8.0362, true},
    {"live_image4.png", 2.6571, false}, {"tid2013_I03.png", 15.7536, true},  {"tid2013_I04.png", 3.6549, false},
    {"tid2013_I06.png", 3.2355, false}, {"tid2013_I08.png", 3.1840, true},   {"tid2013_I19.png", 8.6352, true},
};

// Fraction of the scored crop whose 7×7 window is constant (sigma = 0: the MSCN is round-off).
double FlatFraction(const cv::Mat& image) {
  cv::Mat grey = NiqeGrey(image);
  grey = grey(cv::Rect(0, 0, grey.cols / 96 * 96, grey.rows / 96 * 96));
  cv::Mat lo, hi;
  const cv::Mat k = cv::Mat::ones(7, 7, CV_8U);
  cv::erode(grey, lo, k, cv::Point(-1, -1), 1, cv::BORDER_REPLICATE);
  cv::dilate(grey, hi, k, cv::Point(-1, -1), 1, cv::BORDER_REPLICATE);
  return static_cast<double>(cv::countNonZero(lo == hi)) / grey.total();
}

TEST(Niqe, MatchesPublishedMatlabScores) {
  if (!std::filesystem::exists(kShared / "live_pristine_model.yml")) {
    GTEST_SKIP() << kShared << " is absent: skipping the LIVE conformance check";
  }
  const NiqeModel model = LoadNiqeModel(kShared / "live_pristine_model.yml");
  EXPECT_NEAR(model.mu.sum(), 17.3287655282, 1e-8);
  EXPECT_NEAR(model.cov.trace(), 1.63091883164, 1e-8);
  for (const Published& p : kPublished) {
    const cv::Mat image = ReadImage(kShared / "images" / p.image);
    const double score = NiqeScore(image, model, p.image);
    std::printf("%-16s ours %.4f MATLAB %.4f flat %.2f %%\n", p.image, score, p.matlab, 100 * FlatFraction(image));
    // In flat windows the score depends on the sign of round-off (REFERENCE.md): 5 % there.
    if (p.flat) {
      EXPECT_NEAR(score, p.matlab, 0.05 * p.matlab) << p.image;
    } else {
      EXPECT_NEAR(score, p.matlab, 1e-3) << p.image;
    }
  }
}

TEST(Niqe, FlatImagesAreTheOnesWithOverOnePercentFlatWindows) {
  if (!std::filesystem::exists(kShared / "images")) GTEST_SKIP() << kShared << " is absent";
  for (const Published& p : kPublished) {
    EXPECT_EQ(FlatFraction(ReadImage(kShared / "images" / p.image)) > 0.01, p.flat) << p.image;
  }
}

// Samples of an AGGD with shape alpha and scales beta_l, beta_r: |x| = beta·G^(1/alpha) with
// G ~ Gamma(1/alpha), the side chosen with probability beta_side / (beta_l + beta_r).
std::vector<double> SampleAggd(double alpha, double bl, double br, int n, std::mt19937_64& rng) {
  std::gamma_distribution<double> gamma(1 / alpha, 1.0);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<double> x(n);
  for (double& v : x) {
    const double mag = std::pow(gamma(rng), 1 / alpha);
    v = u(rng) < bl / (bl + br) ? -bl * mag : br * mag;
  }
  return x;
}

TEST(Aggd, RecoversShapeAndScales) {
  std::mt19937_64 rng(7);
  struct Case {
    double alpha, bl, br;
  };
  for (const Case c : {Case{2.0, 1.0, 1.0}, Case{0.8, 0.5, 1.5}, Case{1.5, 0.3, 0.2}, Case{3.0, 2.0, 1.0}, Case{0.5, 1.0, 1.0}}) {
    const std::vector<double> x = SampleAggd(c.alpha, c.bl, c.br, 400000, rng);
    const AggdFit f = FitAggd(x.data(), x.size());
    EXPECT_NEAR(f.alpha, c.alpha, 0.04 * c.alpha) << c.alpha;
    EXPECT_NEAR(f.beta_left, c.bl, 0.02 * c.bl) << c.alpha;
    EXPECT_NEAR(f.beta_right, c.br, 0.02 * c.br) << c.alpha;
  }
}

TEST(Aggd, BinarySearchEqualsFullScan) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-0.1, 0.9);
  std::vector<double> probes = {std::nan(""), -1.0, 0.0, 1e-9, 0.75, 0.9, 10.0};
  for (int k = 0; k < 9801; ++k) {
    // Every grid value, both neighbours' midpoints, and values a hair either side.
    const double a = AggdGridAlpha(k);
    const double r = std::tgamma(2 / a) * std::tgamma(2 / a) / (std::tgamma(1 / a) * std::tgamma(3 / a));
    probes.insert(probes.end(), {r, std::nextafter(r, 0.0), std::nextafter(r, 1.0)});
    if (k + 1 < 9801) {
      const double b = AggdGridAlpha(k + 1);
      const double r2 = std::tgamma(2 / b) * std::tgamma(2 / b) / (std::tgamma(1 / b) * std::tgamma(3 / b));
      probes.push_back((r + r2) / 2);
    }
  }
  for (int i = 0; i < 20000; ++i) probes.push_back(u(rng));
  for (double p : probes) ASSERT_EQ(AggdGridIndex(p), AggdGridIndexFullScan(p)) << p;
  EXPECT_EQ(AggdGridIndex(std::nan("")), 0);  // MATLAB's min of all-NaN: the first element
  EXPECT_DOUBLE_EQ(AggdGridAlpha(0), 0.2);
  EXPECT_NEAR(AggdGridAlpha(9800), 10.0, 1e-12);
}

TEST(ResizeHalf, EqualsMatlabTaps) {
  constexpr double kTaps[8] = {-0.01171875, -0.03515625, 0.11328125, 0.43359375,
                               0.43359375,  0.11328125,  -0.03515625, -0.01171875};
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(0, 255);
  cv::Mat im(14, 18, CV_64F);
  for (int i = 0; i < im.rows * im.cols; ++i) im.at<double>(i) = u(rng);
  auto mirror = [](int j, int n) { return j < 0 ? -j - 1 : j >= n ? 2 * n - 1 - j : j; };
  const cv::Mat out = ResizeHalfMatlab(im);
  ASSERT_EQ(out.rows, 7);
  ASSERT_EQ(out.cols, 9);
  for (int i = 0; i < out.rows; ++i) {
    for (int j = 0; j < out.cols; ++j) {
      double expected = 0;  // the 2-D sum of the separable taps, straight from the definition
      for (int a = 0; a < 8; ++a) {
        for (int b = 0; b < 8; ++b) {
          expected += kTaps[a] * kTaps[b] * im.at<double>(mirror(2 * i - 3 + a, im.rows), mirror(2 * j - 3 + b, im.cols));
        }
      }
      EXPECT_NEAR(out.at<double>(i, j), expected, 1e-10);
    }
  }
  // A constant stays constant exactly (the taps sum to 1 in binary).
  const cv::Mat flat = ResizeHalfMatlab(cv::Mat(20, 20, CV_64F, cv::Scalar(77)));
  EXPECT_EQ(cv::countNonZero(flat != 77), 0);
}

TEST(Mscn, ConstantImageIsZero) {
  for (double c : {0.0, 1.0, 77.0, 255.0}) {
    cv::Mat sigma;
    const cv::Mat m = Mscn(cv::Mat(40, 50, CV_64F, cv::Scalar(c)), &sigma);
    double lo, hi;
    cv::minMaxLoc(m, &lo, &hi);
    EXPECT_LE(std::max(std::abs(lo), std::abs(hi)), 1e-12) << c;
    cv::minMaxLoc(sigma, &lo, &hi);
    EXPECT_LE(hi, 1e-5) << c;
  }
}

TEST(Mscn, RampHasZeroMeanAndReplicateBorder) {
  cv::Mat ramp(30, 30, CV_64F);
  for (int y = 0; y < 30; ++y) {
    for (int x = 0; x < 30; ++x) ramp.at<double>(y, x) = 3.0 * x;
  }
  const cv::Mat m = Mscn(ramp);
  // Away from the border a linear ramp equals its local mean.
  for (int y = 3; y < 27; ++y) EXPECT_NEAR(m.at<double>(y, 15), 0.0, 1e-12);
  // At x = 0 the replicated border pulls the mean up, so the coefficient is negative.
  EXPECT_LT(m.at<double>(15, 0), 0.0);
}

TEST(NiqeGrey, MatlabWeightsAndRounding) {
  cv::Mat bgr(1, 3, CV_8UC3);
  bgr.at<cv::Vec3b>(0, 0) = {0, 0, 255};    // red
  bgr.at<cv::Vec3b>(0, 1) = {0, 255, 0};    // green
  bgr.at<cv::Vec3b>(0, 2) = {255, 255, 255};
  const cv::Mat g = NiqeGrey(bgr);
  EXPECT_EQ(g.at<double>(0, 0), 76.0);   // round(0.298936 * 255 = 76.23)
  EXPECT_EQ(g.at<double>(0, 1), 150.0);  // round(149.70)
  EXPECT_EQ(g.at<double>(0, 2), 255.0);
}

class NiqeFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("mavis_niqe_test_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
};

TEST_F(NiqeFiles, ModelRoundTripAndShapeErrors) {
  std::vector<cv::Mat> images;
  for (int i = 0; i < 12; ++i) images.push_back(SyntheticTexture(480, 384, 100 + i));
  const NiqeModel model = FitNiqeModel(images);
  SaveNiqeModel(dir_ / "m.yml", model);
  const NiqeModel back = LoadNiqeModel(dir_ / "m.yml");
  EXPECT_LT((back.mu - model.mu).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((back.cov - model.cov).cwiseAbs().maxCoeff(), 1e-12);
  // Scoring a training image against its own model gives a small, finite distance.
  EXPECT_LT(NiqeScore(images[0], back), 10.0);

  cv::FileStorage fs((dir_ / "bad.yml").string(), cv::FileStorage::WRITE);
  fs << "mu" << cv::Mat::zeros(1, 35, CV_64F) << "cov" << cv::Mat::eye(36, 36, CV_64F);
  fs.release();
  try {
    LoadNiqeModel(dir_ / "bad.yml");
    FAIL() << "no error for a 1x35 mu";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.yml"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("'mu' is 1x35"), std::string::npos) << e.what();
  }
  WriteFileAtomic(dir_ / "junk.yml", "this is: [not a model");
  EXPECT_THROW(LoadNiqeModel(dir_ / "junk.yml"), InputError);
  EXPECT_THROW(LoadNiqeModel(dir_ / "missing.yml"), InputError);
}

// Found by tests/fuzz (niqe_model): OpenCV allocated the rows x cols a file announced before
// comparing them with its data, so a 100-byte model could ask for gigabytes.
// Found by benchmarks/robustness/mutation_probe.py: a PNG whose IEND chunk had a bad CRC passed
// the silent libpng check (it stops after the image data) and OpenCV's decoder then printed
// "libpng error: IEND: CRC error". Every chunk's CRC is checked up to IEND now.
TEST_F(NiqeFiles, DamagedPngTailIsOneCleanError) {
  WriteImage(dir_ / "good.png", SyntheticTexture(128, 128, 7));
  std::string bytes = ReadTextFile(dir_ / "good.png");
  EXPECT_EQ(ReadImageChecked(dir_ / "good.png").rows, 128);
  bytes.back() = static_cast<char>(bytes.back() ^ 1);  // IEND's CRC
  WriteFileAtomic(dir_ / "tail.png", bytes);
  try {
    ReadImageChecked(dir_ / "tail.png");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("IEND: CRC error"), std::string::npos) << e.what();
  }
  WriteFileAtomic(dir_ / "cut.png", bytes.substr(0, bytes.size() - 12));  // no IEND at all
  EXPECT_THROW(ReadImageChecked(dir_ / "cut.png"), InputError);
}

TEST_F(NiqeFiles, LyingMatrixSizeFailsBeforeAllocating) {
  const std::string lie = "%YAML:1.0\n---\nmu: !!opencv-matrix\n   rows: 1\n   cols: 200000000\n   dt: d\n   data: [ 1. ]\n";
  try {
    ParseNiqeModel(lie, "lie.yml");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("'mu' is 1x200000000, expected 1x36"), std::string::npos) << e.what();
  }
  const std::string nd = "%YAML:1.0\n---\nmu: !!opencv-nd-matrix\n   sizes: [ 40000, 40000 ]\n   dt: d\n   data: [ 1. ]\n";
  EXPECT_THROW(ParseNiqeModel(nd, "nd.yml"), InputError);
  // Found by tests/fuzz (niqe_model): a top level that is a sequence made OpenCV assert
  // (cv::Exception, an internal error) on the lookup of 'mu'.
  EXPECT_THROW(ParseNiqeModel("%YAML:1.0\n---\n- mu\n- cov\n", "seq.yml"), InputError);
  // ... and an empty key made OpenCV's parser throw std::length_error.
  EXPECT_THROW(ParseNiqeModel("%YAML:1.0\n---\nmu: !!opencv-matrix\n   rows: 1\n   : x\n", "key.yml"), InputError);
  // Found by tests/fuzz (niqe_model): OpenCV's parser looped forever on these 19 bytes; the
  // model is now read with yaml-cpp.
  EXPECT_THROW(ParseNiqeModel("%YAML:1.\n L:1\n36\n-", "hang.yml"), InputError);
  // Values are counted against rows x cols.
  EXPECT_THROW(ParseNiqeModel("mu: !!opencv-matrix\n   rows: 1\n   cols: 36\n   dt: d\n   data: [ 1. ]\n", "short.yml"),
               InputError);
}

// The model is read from yaml-cpp's parser events, not a YAML::Node tree (which made a valid
// model take 6 ms under the fuzzer's ASan, docs/fuzzing.md): what the tree's lookups did holds.
TEST_F(NiqeFiles, ModelReaderKeepsTheRulesOfTheNodeLookups) {
  // `n` values, 1 where i % `diagonal` == 0, else 0: mu all ones, cov the identity.
  const auto values = [](int n, int diagonal) {
    std::string s = "[ ";
    for (int i = 0; i < n; ++i) s += std::string(i ? ", " : "") + (i % diagonal == 0 ? "1." : "0.");
    return s + " ]";
  };
  const std::string mu = "{rows: 1, cols: 36, data: " + values(36, 1) + "}";
  const std::string cov = "!!opencv-matrix\n   data: " + values(1296, 37) + "\n   dt: d\n   cols: 36\n   rows: 36\n";
  const auto error = [](const std::string& yaml) {
    try {
      ParseNiqeModel(yaml, "m.yml");
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  // Keys in any order, and other fields of any nesting skipped.
  const std::string other = "name: {nested: [1, {mu: 5}], cov: x}\n? [complex, key]\n: 3\n";
  const NiqeModel m = ParseNiqeModel("%YAML:1.0\n---\n" + other + "cov: " + cov + "mu: " + mu + "\n", "m.yml");
  EXPECT_EQ(m.mu(0), 1.0);
  EXPECT_EQ(m.cov(1, 1), 1.0);
  EXPECT_EQ(m.cov(0, 1), 0.0);
  // The first of two equal keys counts, in the file and in a matrix.
  EXPECT_EQ(error("mu: " + mu + "\nmu: 5\ncov: " + cov), "");
  EXPECT_NE(error("mu: 5\nmu: " + mu + "\ncov: " + cov).find("field 'mu' is not an opencv-matrix"), std::string::npos);
  EXPECT_NE(error("mu: {rows: 2, rows: 1, cols: 36, data: " + values(36, 1) + "}\ncov: " + cov).find("'mu' is 2x36"),
            std::string::npos);
  // Null is missing; an alias is refused (OpenCV never writes one); the first bad value is named.
  EXPECT_NE(error("mu: ~\ncov: " + cov).find("field 'mu' is missing"), std::string::npos);
  EXPECT_NE(error("mu: &m " + mu + "\ncov: *m\n").find("field 'cov' uses a YAML alias"), std::string::npos);
  std::string bad = values(36, 1);
  bad.replace(bad.find("1., 1."), 6, "1., x, .inf");
  bad.erase(bad.rfind(", 1."), 4);
  EXPECT_NE(error("mu: {rows: 1, cols: 36, data: " + bad + "}\ncov: " + cov).find("field 'mu' value 1 is not a number"),
            std::string::npos);
  // yaml-cpp's line numbers are the file's, "%YAML:1.0" counted.
  EXPECT_NE(error("%YAML:1.0\n---\nmu: [ 1,\n").find("line 4, column 1"), std::string::npos);
}

TEST_F(NiqeFiles, BadImagesGiveClearErrors) {
  NiqeModel model;
  model.mu.setZero();
  model.cov.setIdentity();
  auto message = [&](const cv::Mat& image) {
    try {
      NiqeScore(image, model, "x.png");
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message(cv::Mat(1, 1, CV_8UC1, cv::Scalar(3))).find("smaller than one 96 px"), std::string::npos);
  EXPECT_NE(message(cv::Mat(95, 400, CV_8UC3, cv::Scalar(3))).find("x.png: image is 400x95"), std::string::npos);
  EXPECT_NE(message(cv::Mat()).find("empty"), std::string::npos);
  // A truncated PNG is reported by the reader with its name.
  std::vector<uchar> png;
  cv::imencode(".png", SyntheticTexture(200, 200, 5), png);
  std::ofstream(dir_ / "cut.png", std::ios::binary).write(reinterpret_cast<const char*>(png.data()), png.size() / 3);
  EXPECT_THROW(ReadImage(dir_ / "cut.png"), InputError);
}

TEST_F(NiqeFiles, CollectImagesWalksFoldersSorted) {
  std::filesystem::create_directories(dir_ / "b");
  for (const char* f : {"b/2.png", "b/10.png", "a.jpg", "notes.txt"}) WriteFileAtomic(dir_ / f, "x");
  const auto found = CollectImages({dir_});
  ASSERT_EQ(found.size(), 3u);
  EXPECT_EQ(found[0].filename(), "a.jpg");
  EXPECT_EQ(found[1].filename(), "10.png");
  EXPECT_EQ(found[2].filename(), "2.png");
}

TEST(Niqe, RisesWithDefocusBlur) {
  const cv::Mat sharp = SyntheticTexture(640, 480, 21);
  std::vector<cv::Mat> train;
  for (int i = 0; i < 12; ++i) train.push_back(SyntheticTexture(640, 480, 200 + i));
  const NiqeModel model = FitNiqeModel(train);
  cv::Mat blurred;
  cv::GaussianBlur(sharp, blurred, cv::Size(), 3.0);
  EXPECT_GT(NiqeScore(blurred, model), NiqeScore(sharp, model) + 1.0);
}

}  // namespace
}  // namespace mavis
