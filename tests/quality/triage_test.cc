#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "core/parallel.h"
#include "datasets/capture_log.h"
#include "quality/synthetic.h"
#include "quality/triage.h"
#include "tests/xml_check.h"

namespace mavis {
namespace {

// A panning flight over one textured scene: frames are crops moving along x, blurred with a
// 1-D motion kernel of known length and random direction (seeded), plus sensor noise.
// Blur lengths keep a ±0.5 px guard band around the 3 px decision boundary.
struct Flight {
  std::vector<cv::Mat> frames;
  std::vector<double> blur_px;
};

Flight MakeFlight(int n, std::uint64_t seed) {
  constexpr int kW = 640, kH = 480, kMargin = 24, kStep = 12;
  const cv::Mat scene = SyntheticTexture(kW + 2 * kMargin + kStep * n, kH + 2 * kMargin + 40, seed);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  Flight f;
  f.frames.resize(n);
  f.blur_px.resize(n);
  std::vector<double> angle(n), noise_seed(n);
  for (int i = 0; i < n; ++i) {
    f.blur_px[i] = u(rng) < 0.3 ? 3.5 + 11.5 * u(rng) : 2.5 * u(rng);
    angle[i] = 180 * u(rng);
  }
  ParallelFor(n, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const int y = static_cast<int>(20 + 20 * std::sin(0.1 * i));
      const cv::Mat crop = scene(cv::Rect(kStep * static_cast<int>(i), y, kW + 2 * kMargin, kH + 2 * kMargin));
      const cv::Mat blurred = MotionBlur(crop, f.blur_px[i], angle[i])(cv::Rect(kMargin, kMargin, kW, kH));
      cv::Mat noise(kH, kW, CV_32FC3), frame;
      cv::theRNG().state = seed * 1000 + i;
      cv::randn(noise, 0, 2.0);
      blurred.convertTo(frame, CV_32FC3);
      frame += noise;
      frame.convertTo(f.frames[i], CV_8UC3);
    }
  });
  return f;
}

NiqeModel SyntheticModel() {
  std::vector<cv::Mat> train;
  for (int i = 0; i < 12; ++i) train.push_back(SyntheticTexture(640, 480, 500 + i));
  return FitNiqeModel(train);
}

struct Score {
  double precision, recall;
};

Score Evaluate(const std::vector<FrameQuality>& r, const std::vector<double>& blur, const TriageOptions& o) {
  const nlohmann::json m = TriageMetrics(r, blur, o);
  return {m["ground_truth"]["precision"].get<double>(), m["ground_truth"]["recall"].get<double>()};
}

TEST(Triage, CatchesMotionBlurBetterThanNiqeAlone) {
  const Flight flight = MakeFlight(150, 42);
  const NiqeModel model = SyntheticModel();
  TriageOptions options;
  std::vector<FrameMeasures> measures(flight.frames.size());
  std::vector<int> ids;
  for (std::size_t i = 0; i < flight.frames.size(); ++i) {
    measures[i] = MeasureFrame(flight.frames[i], options, model);
    ids.push_back(static_cast<int>(i));
  }
  const std::vector<FrameQuality> combined = DecideTriage(ids, measures, options);
  const Score c = Evaluate(combined, flight.blur_px, options);
  TriageOptions niqe_only = options;
  niqe_only.policy = "niqe";
  const Score q = Evaluate(DecideTriage(ids, measures, niqe_only), flight.blur_px, niqe_only);
  std::printf("combined: precision %.3f recall %.3f; niqe-only: precision %.3f recall %.3f\n", c.precision, c.recall,
              q.precision, q.recall);
  double blurred_max = 0, sharp_min = 10;
  for (std::size_t i = 0; i < combined.size(); ++i) {
    if (flight.blur_px[i] > 3) blurred_max = std::max(blurred_max, combined[i].relative_sharpness);
    if (flight.blur_px[i] < 3) sharp_min = std::min(sharp_min, combined[i].relative_sharpness);
  }
  std::printf("relative sharpness: blurred frames at most %.3f, sharp frames at least %.3f (threshold %.3f)\n",
              blurred_max, sharp_min, options.relative_threshold);
  EXPECT_GE(c.recall, 0.95);
  EXPECT_GE(c.precision, 0.95);
  const double f_combined = 2 * c.precision * c.recall / (c.precision + c.recall);
  const double f_niqe = q.precision + q.recall > 0 ? 2 * q.precision * q.recall / (q.precision + q.recall) : 0;
  EXPECT_GT(f_combined, f_niqe + 0.1);
  for (const FrameQuality& r : combined) EXPECT_EQ(r.keep, r.reason.empty()) << r.frame;
}

// A scan whose content changes completely from frame to frame (a spiral around a column turns
// ~20 degrees a frame): every frame is a different scene, with a textureless "column" of varying
// width and place, and a varying contrast. The neighbours say little about a frame's detail, so
// sharp frames must still be kept, and frames blurred well beyond 3 px still dropped.
TEST(Triage, KeepsSharpFramesWhenContentChangesBetweenNeighbours) {
  constexpr int kN = 60, kW = 640, kH = 480;
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<double> blur(kN), angle(kN), contrast(kN), column_x(kN), column_w(kN);
  for (int i = 0; i < kN; ++i) {
    blur[i] = u(rng) < 0.2 ? 6.0 + 6.0 * u(rng) : 2.0 * u(rng);
    angle[i] = 180 * u(rng);
    contrast[i] = 0.4 + 0.8 * u(rng);
    column_w[i] = 80 + 240 * u(rng);
    column_x[i] = (kW - column_w[i]) * u(rng);
  }
  std::vector<cv::Mat> frames(kN);
  ParallelFor(kN, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      cv::Mat scene = SyntheticTexture(kW + 48, kH + 48, 900 + i), f;
      scene.convertTo(f, CV_32FC3, contrast[i], 128 * (1 - contrast[i]));
      f(cv::Rect(24 + static_cast<int>(column_x[i]), 0, static_cast<int>(column_w[i]), kH + 48)) = cv::Scalar(120, 120, 120);
      f.convertTo(scene, CV_8UC3);
      const cv::Mat blurred = MotionBlur(scene, blur[i], angle[i])(cv::Rect(24, 24, kW, kH));
      cv::Mat noise(kH, kW, CV_32FC3);
      cv::theRNG().state = 5000 + i;
      cv::randn(noise, 0, 2.0);
      blurred.convertTo(f, CV_32FC3);
      f += noise;
      f.convertTo(frames[i], CV_8UC3);
    }
  });
  TriageOptions options;
  options.policy = "relative";  // NIQE plays no part here; skip fitting a model
  std::vector<FrameMeasures> measures(kN);
  std::vector<int> ids(kN);
  for (int i = 0; i < kN; ++i) {
    measures[i].sharpness = MeasureSharpness(frames[i], options.fine_sigma, options.tiles_x, options.tiles_y);
    ids[i] = i;
  }
  const std::vector<FrameQuality> r = DecideTriage(ids, measures, options);
  int sharp = 0, sharp_dropped = 0, blurred = 0, blurred_dropped = 0;
  for (int i = 0; i < kN; ++i) {
    (blur[i] > 3 ? blurred : sharp) += 1;
    (blur[i] > 3 ? blurred_dropped : sharp_dropped) += !r[i].keep;
  }
  std::printf("changing content: %d of %d sharp frames dropped, %d of %d blurred frames dropped\n", sharp_dropped,
              sharp, blurred_dropped, blurred);
  ASSERT_GT(blurred, 5);
  EXPECT_LE(sharp_dropped, sharp / 20);  // at most 5 %
  EXPECT_GE(blurred_dropped, blurred * 9 / 10);
}

// Frames within blur_band_px of the threshold are counted apart; the strict figures keep them.
TEST(Triage, MetricsReportTheAmbiguousBandApart) {
  const std::vector<double> blur = {1.0, 2.8, 3.2, 8.0, 9.0, 1.5, std::nan("")};
  const std::vector<bool> keep = {true, false, true, false, true, true, false};
  std::vector<FrameQuality> r(blur.size());
  for (std::size_t i = 0; i < r.size(); ++i) r[i].keep = keep[i];
  const nlohmann::json gt = TriageMetrics(r, blur, TriageOptions{})["ground_truth"];
  EXPECT_EQ(gt["labelled_frames"], 4);  // 1.0, 8.0, 9.0, 1.5 (NaN is unlabelled)
  EXPECT_EQ(gt["true_drops"], 1);
  EXPECT_EQ(gt["missed"], 1);
  EXPECT_EQ(gt["false_drops"], 0);
  EXPECT_DOUBLE_EQ(gt["recall"].get<double>(), 0.5);
  EXPECT_EQ(gt["ambiguous"]["frames"], 2);
  EXPECT_EQ(gt["ambiguous"]["dropped"], 1);
  EXPECT_EQ(gt["strict"]["labelled_frames"], 6);
  EXPECT_EQ(gt["strict"]["false_drops"], 1);  // 2.8 px dropped
  EXPECT_EQ(gt["strict"]["missed"], 2);       // 3.2 and 9.0 px kept
}

// Blur of one side of the frame (parallax) lowers the tiles there and leaves the others.
TEST(Sharpness, PartialBlurLowersOnlyItsTiles) {
  const cv::Mat sharp = SyntheticTexture(640, 480, 77);
  cv::Mat partial = sharp.clone();
  MotionBlur(sharp, 8.0, 0.0)(cv::Rect(0, 0, 320, 480)).copyTo(partial(cv::Rect(0, 0, 320, 480)));
  const DirectionalSharpness a = MeasureSharpness(sharp, 0.7, 4, 3), b = MeasureSharpness(partial, 0.7, 4, 3);
  ASSERT_EQ(a.NumTiles(), 12);
  for (int ty = 0; ty < 3; ++ty) {
    for (int tx = 0; tx < 4; ++tx) {
      const int t = ty * 4 + tx;
      const double rel = b.Ratio(t, 0) / a.Ratio(t, 0);
      if (tx < 2) {
        EXPECT_LT(rel, 0.6) << "tile " << t;
      } else if (tx == 3) {
        EXPECT_NEAR(rel, 1.0, 1e-9) << "tile " << t;
        EXPECT_NEAR(b.Ratio(t, 2) / a.Ratio(t, 2), 1.0, 1e-9) << "tile " << t;
      }
    }
  }
  EXPECT_THROW(MeasureSharpness(cv::Mat(40, 40, CV_8UC1, cv::Scalar(1)), 0.7, 4, 3), InputError);
}

TEST(Triage, OptionsAreChecked) {
  TriageOptions o;
  o.policy = "fancy";
  EXPECT_THROW(o.Check(), InputError);
  o = {};
  o.relative_threshold = 0;
  EXPECT_THROW(o.Check(), InputError);
  o = {};
  o.isotropy_veto = 0;
  EXPECT_THROW(o.Check(), InputError);
  o = {};
  o.s_dis = 1.5;
  EXPECT_THROW(o.Check(), InputError);
  o = {};
  o.tiles_x = 0;
  EXPECT_THROW(o.Check(), InputError);
  o = {};
  o.blur_band_px = -1;
  EXPECT_THROW(o.Check(), InputError);
}

TEST(Triage, FigureIsWellFormedXmlWhateverTheReasons) {
  // Every character XML gives a meaning, in the reasons the figure shows as tooltips.
  std::vector<FrameQuality> results(6);
  for (int i = 0; i < 6; ++i) {
    results[i].frame = i;
    results[i].niqe = 3 + i, results[i].niqe_norm = 0.1 * i, results[i].sharpness = 10 - i;
    results[i].keep = i % 2 == 0;
    if (!results[i].keep) results[i].reason = "sharpness 0.8 < 0.87 & \"blur\" > 'x' ]]> <!-- </svg>";
  }
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "mavis_triage_xml_test";
  std::filesystem::remove_all(dir);
  WriteTriageOutputs(dir, results, TriageOptions{}, nlohmann::json::object());
  const std::string svg = ReadTextFile(dir / "quality.svg");
  EXPECT_EQ(test::XmlError(svg), "") << svg;
  EXPECT_NE(svg.find("&lt;/svg&gt;"), std::string::npos);
  // The check itself catches what the writer once did: a raw '<' in a title.
  EXPECT_NE(test::XmlError("<svg><title>0.8 < 0.87</title></svg>"), "");
}

TEST(Triage, RunsOnACaptureLog) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("mavis_triage_test_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  const Flight flight = MakeFlight(30, 9);
  {
    CaptureLogWriter writer(dir / "log");
    for (int i = 0; i < 30; ++i) {
      CaptureFrame f;
      f.id = 100 + i;
      f.timestamp = 0.1 * i;
      f.exposure = 0.01;
      f.blur_px = flight.blur_px[i];
      f.instance = i < 20 ? 1 : 2;
      writer.AddFrame(f, flight.frames[i]);
    }
    CaptureLog meta;
    meta.camera = Camera::Pinhole(640, 480, 500, 500, 320, 240);
    meta.source = "simulator";
    writer.Finish(meta);
  }
  const std::filesystem::path model_path = dir / "model.yml";
  SaveNiqeModel(model_path, SyntheticModel());
  TriageOptions options;
  options.model = model_path.string();
  const nlohmann::json m = RunTriage(options, dir / "log", dir / "out");
  EXPECT_EQ(m["frames"], 30);
  EXPECT_EQ(m["kept"].get<int>() + m["dropped"].get<int>(), 30);
  // The neighbour comparisons say what order they assume.
  EXPECT_EQ(m["neighbours"]["order"], "timestamp");
  EXPECT_EQ(m["neighbours"]["window"], options.window);
  ASSERT_TRUE(m.contains("ground_truth"));
  EXPECT_GE(m["ground_truth"]["recall"].get<double>(), 0.9);
  for (const char* f : {"quality.csv", "keep.txt", "quality.svg", "metrics.json"}) {
    EXPECT_TRUE(std::filesystem::is_regular_file(dir / "out" / f)) << f;
  }
  // The figure is well-formed SVG: reasons such as "relative sharpness 0.8 < 0.87" are escaped
  // (a raw '<' made browsers show the report's triage figure as a broken image).
  const std::string svg = ReadTextFile(dir / "out" / "quality.svg");
  EXPECT_EQ(test::XmlError(svg), "");
  EXPECT_EQ(svg.find(" < "), std::string::npos);
  if (m["dropped_by_reason"].contains("blur")) {
    EXPECT_NE(svg.find(" &lt; "), std::string::npos);
  }
  // A thumbnail per dropped frame (fewer than `thumbnails` here), none for the kept ones.
  int thumbs = 0;
  if (std::filesystem::exists(dir / "out" / "thumbs")) {
    for (const auto& e : std::filesystem::directory_iterator(dir / "out" / "thumbs")) {
      const cv::Mat t = ReadImage(e.path());
      EXPECT_EQ(t.cols, options.thumbnail_width) << e.path();
      ++thumbs;
    }
  }
  EXPECT_EQ(thumbs, m["dropped"].get<int>());
  const std::string keep = ReadTextFile(dir / "out" / "keep.txt");
  const std::string csv = ReadTextFile(dir / "out" / "quality.csv");
  EXPECT_EQ(csv.substr(0, csv.find('\n')), "frame,niqe,niqe_norm,sharpness,relative_sharpness,keep,reason");
  EXPECT_EQ(static_cast<int>(std::count(keep.begin(), keep.end(), '\n')), m["kept"].get<int>());

  // Only the frames taken for the chosen instances are scored; a choice matching none is an error.
  TriageOptions only2 = options;
  only2.instances = {2};
  const nlohmann::json m2 = RunTriage(only2, dir / "log", dir / "out_2");
  EXPECT_EQ(m2["frames"], 10);
  EXPECT_EQ(m2["frames_other_instances"], 20);
  std::istringstream kept2(ReadTextFile(dir / "out_2" / "keep.txt"));
  for (int id; kept2 >> id;) EXPECT_GE(id, 120);
  only2.instances = {7};
  try {
    RunTriage(only2, dir / "log", dir / "out_7");
    ADD_FAILURE() << "no error for instances no frame was taken for";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("TriageOptions.instances [7]"), std::string::npos) << e.what();
  }

  // A truncated frame stops the stage with an error naming it, before any output is written.
  const std::filesystem::path frame = CollectImages({dir / "log"}).at(3);
  const std::string bytes = ReadTextFile(frame);
  WriteFileAtomic(frame, bytes.substr(0, bytes.size() / 2));
  try {
    RunTriage(options, dir / "log", dir / "out2");
    ADD_FAILURE() << "no error for a truncated frame";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(frame.filename().string()), std::string::npos) << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "out2" / "keep.txt"));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mavis
