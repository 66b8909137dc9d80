#include "pipeline/figures.h"

#include <regex>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "core/hash.h"
#include "tests/pipeline/report_inputs.h"
#include "tests/xml_check.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

class FiguresTest : public testing::Test {
 protected:
  void SetUp() override {
    work_ = fs::temp_directory_path() / "mavis_figures_test";
    fs::remove_all(work_);
    in_ = test::WriteFlightStandIn(work_);
  }
  std::string Site() const {
    return SiteFromAboveSvg(in_.segment / "segments.ply", nlohmann::json::parse(ReadTextFile(in_.plan / "plan.json")),
                            in_.plan, nlohmann::json::parse(ReadTextFile(in_.fly / "manifest.json"))["metrics"],
                            ReadTum(in_.fly / "log" / "body_gt.tum"));
  }
  // The width in pixels of the footprint rectangle whose title starts with `title`.
  static double FootprintWidth(const std::string& svg, const std::string& title) {
    std::smatch m;
    const std::regex rect("<rect [^>]*width=\"([0-9.]+)\"[^>]*><title>" + title);
    return std::regex_search(svg, m, rect) ? std::stod(m[1]) : 0.0;
  }
  fs::path work_;
  test::FlightStandIn in_;
};

TEST_F(FiguresTest, SiteFromAboveColoursEachInstanceByItsCoverage) {
  const std::string svg = Site();
  EXPECT_EQ(test::XmlError(svg), "");
  EXPECT_NE(svg.find("column 7: coverage 97.0 %"), std::string::npos);
  EXPECT_NE(svg.find("wall 3: coverage 85.0 %"), std::string::npos);
  EXPECT_NE(svg.find("planned scan path of column 7"), std::string::npos);
  EXPECT_NE(svg.find("planned transit"), std::string::npos);
  EXPECT_NE(svg.find("<title>flown path</title>"), std::string::npos);
  // 0.6 m of column and 8 m of wall at the same scale (the room is ~12 m wide in ~900 px).
  const double column = FootprintWidth(svg, "column 7"), wall = FootprintWidth(svg, "wall 3");
  EXPECT_GT(column, 30);
  EXPECT_NEAR(wall / column, 8 / 0.6, 0.1);
  // The embedded point image decodes and shows the wall and column darker than the floor.
  const std::string tag = "base64,";
  const std::size_t at = svg.find(tag), end = svg.find('"', at);
  ASSERT_NE(at, std::string::npos);
  const std::string png = Base64Decode(svg.substr(at + tag.size(), end - at - tag.size()));
  const cv::Mat image = cv::imdecode(std::vector<uchar>(png.begin(), png.end()), cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(image.empty());
  double darkest = 255;
  cv::minMaxLoc(image, &darkest);
  EXPECT_LT(darkest, 100);
}

TEST_F(FiguresTest, ASinglePointFarAwayDoesNotShrinkTheSite) {
  const PlyData before = ReadPly(in_.segment / "segments.ply");
  const PlyElement& old = before.Require("vertex");
  PlyData ply;
  PlyElement& v = ply.Add("vertex");
  for (const char* axis : {"x", "y", "z"}) {
    std::vector<float> values = old.Get<float>(axis);
    values.push_back(std::string(axis) == "x" ? 20000.f : 3.f);
    v.Set(axis, values);
  }
  std::vector<std::uint8_t> label = old.Get<std::uint8_t>("label");
  std::vector<std::int32_t> instance = old.Get<std::int32_t>("instance");
  label.push_back(std::uint8_t(Label::kWall)), instance.push_back(-1);
  v.Set("label", label), v.Set("instance", instance);
  WritePly(in_.segment / "segments.ply", ply);
  const std::string svg = Site();
  EXPECT_EQ(test::XmlError(svg), "");
  EXPECT_GT(FootprintWidth(svg, "column 7"), 30);
}

TEST_F(FiguresTest, WithoutPlanOrSegmentsTheFlightStillDraws) {
  const std::string svg = SiteFromAboveSvg({}, nlohmann::json(), {}, nlohmann::json::object(), ReadTum(in_.fly / "log" / "body_gt.tum"));
  EXPECT_EQ(test::XmlError(svg), "");
  EXPECT_NE(svg.find("<title>flown path</title>"), std::string::npos);
}

TEST_F(FiguresTest, TrackingErrorIsTheDistanceToTheReference) {
  const nlohmann::json flight = nlohmann::json::parse(ReadTextFile(in_.fly / "manifest.json"))["metrics"];
  const std::string svg =
      TrackingSvg(ReadTum(in_.fly / "log" / "body_gt.tum"), ReadTum(in_.fly / "log" / "reference_body.tum"), flight);
  EXPECT_EQ(test::XmlError(svg), "");
  EXPECT_NE(svg.find("RMSE 2.00 cm, max 2.00 cm"), std::string::npos) << svg.substr(0, 600);
  // 1.5 m radius once round in 40 s: 0.236 m/s.
  EXPECT_NE(svg.find("max 0.24 m/s"), std::string::npos);
  EXPECT_NE(svg.find("<title>column 7</title>"), std::string::npos);
}

TEST_F(FiguresTest, TrackingNeedsBothTrajectories) {
  const std::vector<TimedPose> body = ReadTum(in_.fly / "log" / "body_gt.tum");
  EXPECT_THROW(TrackingSvg(body, {}, nlohmann::json::object()), InputError);
  EXPECT_THROW(TrackingSvg({body[0]}, body, nlohmann::json::object()), InputError);
}

TEST_F(FiguresTest, TrainingCurveShowsHeldOutPsnrWhereMeasured) {
  WriteFileAtomic(work_ / "curve.csv",
                  "iteration,loss,psnr,gaussians,test_psnr,test_psnr_masked\n"
                  "10,0.4,10.5,1000,,\n20,0.3,12.5,1000,11.0,14.0\n30,0.2,15.0,1200,,\n");
  const std::string svg = TrainingCurveSvg(work_ / "curve.csv");
  EXPECT_EQ(test::XmlError(svg), "");
  EXPECT_NE(svg.find("held-out, masked"), std::string::npos);
  EXPECT_NE(svg.find("<title>20: 11</title>"), std::string::npos);  // the held-out dot
  WriteFileAtomic(work_ / "empty.csv", "iteration,loss,psnr,gaussians,test_psnr,test_psnr_masked\n");
  EXPECT_EQ(TrainingCurveSvg(work_ / "empty.csv"), "");
}

}  // namespace
}  // namespace mavis
