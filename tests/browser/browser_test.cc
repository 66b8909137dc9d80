// Opens the batch report and the Gaussian Splatting viewer in headless Chromium, driven over
// the DevTools protocol on a pipe (--remote-debugging-pipe: NUL-terminated JSON on fds 3/4), and
// fails on any console error or uncaught exception, any image that does not decode, any link
// that is not relative or points at no file, and a viewer canvas that stays background.
// The report is made in-process from stand-in stage results around a Gaussian model written
// here (a few thousand Gaussians, no training run); the viewer alone by the `mavis view` binary.
// Screenshots and Chromium's log go to MAVIS_BROWSER_OUT. Skips when Chromium is missing
// (MAVIS_CHROMIUM names one explicitly).
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/fs.h"
#include "core/image.h"
#include "pipeline/report.h"
#include "quality/triage.h"
#include "splatting/gaussians.h"
#include "tests/browser/chromium.h"
#include "tests/e2e/run_command.h"
#include "tests/pipeline/report_inputs.h"
#include "tests/xml_check.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using test::Browser;
using test::CheckPage;
using test::CheckViewer;
using test::FindChromium;
using test::WriteManifest;

Gaussians Column() {
  Gaussians g;
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0, 1);
  const int n = 4000;
  g.Resize(n);
  g.SetZero();
  for (int i = 0; i < n; ++i) {
    const float a = 2 * float(M_PI) * u(rng), z = 2 * u(rng);
    g.means[3 * i] = 1 + 0.3f * std::cos(a), g.means[3 * i + 1] = 2 + 0.3f * std::sin(a), g.means[3 * i + 2] = z;
    for (int k = 0; k < 3; ++k) g.log_scales[3 * i + k] = std::log(0.04f);
    g.rotations[4 * i] = 1;
    g.opacities[i] = 3;  // logit: about 0.95
    const bool stripe = int(z * 5) % 2 == 0;
    g.sh_dc[3 * i] = stripe ? 1.5f : -1, g.sh_dc[3 * i + 1] = stripe ? 0.5f : 0.8f, g.sh_dc[3 * i + 2] = stripe ? -1 : 1.5f;
  }
  return g;
}

// A view set of four cameras on a circle of 3.5 m around the column, looking at its middle.
json ViewSet() {
  json train = json::array();
  for (int i = 0; i < 4; ++i) {
    const double a = i * M_PI / 2;
    const Eigen::Vector3d target(1, 2, 1), eye = target + Eigen::Vector3d(3.5 * std::cos(a), 3.5 * std::sin(a), 0.5);
    const Eigen::Vector3d z = (target - eye).normalized();
    const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized(), y = z.cross(x);
    Eigen::Matrix3d r;
    r << x, y, z;
    const Eigen::Quaterniond q(r);
    train.push_back({{"frame", i}, {"image", fmt::format("frames/{:06d}.png", i)},
                     {"world_from_cam", {eye.x(), eye.y(), eye.z(), q.x(), q.y(), q.z(), q.w()}}});
  }
  return {{"camera", {{"model", "PINHOLE"}, {"width", 320}, {"height", 240}, {"params", {280, 280, 160, 120}}}},
          {"instance", 7}, {"train", train}, {"test", json::array()}};
}

class BrowserTest : public testing::Test {
 protected:
  void SetUp() override {
    chromium_ = FindChromium();
    if (!chromium_) GTEST_SKIP() << "Chromium not found (install Debian's chromium or set MAVIS_CHROMIUM)";
    out_ = MAVIS_BROWSER_OUT;
    fs::remove_all(out_ / "work");
    fs::create_directories(out_ / "work");
  }

  std::optional<fs::path> chromium_;
  fs::path out_;
};

TEST_F(BrowserTest, ViewerFromTheCommandLineDrawsTheModel) {
  const fs::path work = out_ / "work";
  WriteGaussiansPly(work / "model.ply", Column());
  WriteFileAtomic(work / "views.json", ViewSet().dump(2));
  const test::CommandResult r = test::RunMavis(
      fmt::format("view {} --views {} --out {}", (work / "model.ply").string(), (work / "views.json").string(),
                  (work / "viewer").string()));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  Browser browser(*chromium_, out_);
  CheckViewer(browser, work / "viewer" / "index.html", out_, "viewer.png");
}

TEST_F(BrowserTest, ReportEmbedsAViewerPerModel) {
  // Stand-ins of a triage, a refine and a splat result, laid out as in a work folder; the
  // triage figure is the real writer's, with markup characters in a drop reason.
  const fs::path work = out_ / "work";
  const fs::path triage = work / "triage" / std::string(64, 'd');
  WriteManifest(triage, "triage", "triage", json::object());
  std::vector<FrameQuality> frames(40);
  for (int i = 0; i < 40; ++i) {
    frames[i].frame = i, frames[i].niqe_norm = 0.3 + 0.01 * (i % 7), frames[i].relative_sharpness = 1 - 0.02 * (i % 5);
    if (i % 13 == 5) frames[i].keep = false, frames[i].reason = "relative sharpness 0.41 < 0.6 & \"blurred\"";
  }
  WriteTriageOutputs(triage, frames, TriageOptions{}, json::object());
  // The thumbnails RunTriage writes of the dropped frames, shown in the report's triage strip.
  for (const FrameQuality& f : frames)
    if (!f.keep) WriteImage(triage / "thumbs" / fmt::format("{:06d}.jpg", f.frame), cv::Mat(90, 160, CV_8UC3, cv::Scalar(90, 90, 200)));
  const fs::path refine = work / "refine" / std::string(64, 'b'), splat = work / "splat" / "7" / std::string(64, 'c');
  const json corrections = {{"frames", 30}, {"median_m", 0.004}, {"p95_m", 0.011}, {"median_deg", 0.05},
                            {"p95_deg", 0.2}, {"histogram_m", {{"max", 0.02}, {"counts", {9, 8, 6, 3, 2, 1, 0, 0, 0, 0, 0, 1}}}},
                            {"histogram_deg", {{"max", 0.3}, {"counts", {12, 9, 5, 2, 1, 0, 0, 0, 0, 0, 0, 1}}}}};
  const json reprojection = {{"prior", {{"max", 3.0}, {"counts", {50, 80, 60, 40, 30, 20, 10, 8, 6, 4, 2, 9}}}},
                              {"refined", {{"max", 3.0}, {"counts", {300, 120, 30, 8, 2, 1, 0, 0, 0, 0, 0, 0}}}}};
  WriteManifest(refine, "refine", "refine",
                {{"metrics", {{"corrections", corrections}, {"reprojection_histograms", reprojection},
                              {"reprojection_prior", {{"observations", 319}, {"median_px", 0.9}, {"p95_px", 2.6}}},
                              {"reprojection", {{"observations", 461}, {"median_px", 0.2}, {"p95_px", 0.6}}}}}});
  WriteFileAtomic(refine / "views" / "7.json", ViewSet().dump(2));
  WriteManifest(splat, "splat/7", "splat",
                {{"inputs", {{"refine", {{"stage", "refine"}, {"key", std::string(64, 'b')}}}}},
                 {"parameters", {{"instance", {{"id", 7}, {"class", "column"}}}}},
                 {"metrics", {{"psnr", 25.5}, {"ssim", 0.8}, {"gaussians", 4000}, {"test_views", 1},
                              {"views", {{{"view", "000001"}, {"psnr", 25.5}, {"ssim", 0.8}}}}}}});
  WriteGaussiansPly(splat / "model.ply", Column());
  cv::Mat render(60, 240, CV_8UC3, cv::Scalar(40, 120, 200));
  WriteImage(splat / "renders" / "000001.png", render);
  WriteFileAtomic(splat / "curve.csv", "iteration,loss,psnr,gaussians,test_psnr,test_psnr_masked\n"
                                       "10,0.4,10.5,1000,,\n20,0.3,12.5,1000,11.0,\n30,0.2,15.0,1200,13.0,\n");
  const test::FlightStandIn flight = test::WriteFlightStandIn(work);

  setenv("MAVIS_WEB_DIR", MAVIS_SOURCE_DIR "/web", /*overwrite=*/0);
  StageContext ctx;
  ctx.stage_id = "report";
  ctx.out_dir = work / "report";
  ctx.inputs = {{"triage", triage},      {"refine", refine},   {"splat/7", splat},
                {"segment", flight.segment}, {"plan", flight.plan}, {"fly", flight.fly}};
  fs::create_directories(ctx.out_dir);
  RunReportStage(ctx);

  Browser browser(*chromium_, out_);
  const std::vector<fs::path> viewers = CheckPage(browser, ctx.out_dir / "index.html", out_, "report.png");
  const std::string html = ReadTextFile(ctx.out_dir / "index.html");
  for (const char* figure : {"refine_corrections.svg", "refine_reprojection.svg", "fly_site.svg", "fly_tracking.svg", "splat_7_curve.svg"}) {
    ASSERT_TRUE(fs::exists(ctx.out_dir / figure)) << figure;
    EXPECT_EQ(test::XmlError(ReadTextFile(ctx.out_dir / figure)), "") << figure;
    EXPECT_NE(html.find(figure), std::string::npos) << figure;
  }
  EXPECT_NE(html.find("splat_7_view_000001.jpg"), std::string::npos);
  EXPECT_NE(html.find("000001: PSNR 25.5 dB, SSIM 0.8"), std::string::npos);
  EXPECT_NE(html.find("lowest instance coverage 85.0 %"), std::string::npos);
  EXPECT_NE(html.find("pose corrections median 4.0 mm"), std::string::npos);
  EXPECT_NE(html.find("triage_thumb_000005.jpg"), std::string::npos);
  EXPECT_NE(html.find("frame 5: relative sharpness 0.41 &lt; 0.6 &amp; &quot;blurred&quot;"), std::string::npos);
  ASSERT_EQ(viewers.size(), 1u) << "the report links one viewer per splat stage";
  CheckViewer(browser, viewers[0], out_, "report_viewer.png");
}

}  // namespace
}  // namespace mavis
