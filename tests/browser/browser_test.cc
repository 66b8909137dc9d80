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

#include "tests/e2e/run_command.h"
#include "core/fs.h"
#include "core/image.h"
#include "pipeline/report.h"
#include "quality/triage.h"
#include "splatting/gaussians.h"
#include "tests/xml_check.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kWidth = 1024, kHeight = 768;

std::optional<fs::path> FindChromium() {
  if (const char* env = std::getenv("MAVIS_CHROMIUM"); env != nullptr && *env != '\0') return fs::path(env);
  const char* path = std::getenv("PATH");
  if (path == nullptr) return std::nullopt;
  std::string dirs = path;
  for (std::size_t start = 0; start <= dirs.size();) {
    const std::size_t end = std::min(dirs.find(':', start), dirs.size());
    for (const char* name : {"chromium", "chromium-browser", "google-chrome"}) {
      const fs::path candidate = fs::path(dirs.substr(start, end - start)) / name;
      if (::access(candidate.c_str(), X_OK) == 0) return candidate;
    }
    start = end + 1;
  }
  return std::nullopt;
}

std::vector<unsigned char> DecodeBase64(const std::string& text) {
  std::vector<unsigned char> out;
  std::uint32_t acc = 0;
  int bits = 0;
  for (char c : text) {
    int v = -1;
    if (c >= 'A' && c <= 'Z') v = c - 'A';
    else if (c >= 'a' && c <= 'z') v = c - 'a' + 26;
    else if (c >= '0' && c <= '9') v = c - '0' + 52;
    else if (c == '+') v = 62;
    else if (c == '/') v = 63;
    if (v < 0) continue;
    acc = acc << 6 | v, bits += 6;
    if (bits >= 8) bits -= 8, out.push_back(static_cast<unsigned char>(acc >> bits));
  }
  return out;
}

// Headless Chromium with one page, spoken to over the DevTools protocol on a pipe.
class Browser {
 public:
  Browser(const fs::path& chromium, const fs::path& out_dir) {
    int to_browser[2], from_browser[2];
    if (::pipe(to_browser) != 0 || ::pipe(from_browser) != 0) throw std::runtime_error("pipe failed");
    profile_ = out_dir / "profile";
    fs::remove_all(profile_);
    const std::vector<std::string> args = {
        chromium.string(), "--headless", "--no-sandbox", "--remote-debugging-pipe", "--no-first-run",
        "--no-default-browser-check", "--disable-extensions", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--user-data-dir=" + profile_.string(), fmt::format("--window-size={},{}", kWidth, kHeight), "about:blank"};
    pid_ = ::fork();
    if (pid_ == 0) {
      const int log = ::open((out_dir / "chromium.log").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      ::dup2(log, 1), ::dup2(log, 2);
      ::dup2(to_browser[0], 3), ::dup2(from_browser[1], 4);
      std::vector<char*> argv;
      for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
      argv.push_back(nullptr);
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
    ::close(to_browser[0]), ::close(from_browser[1]);
    write_ = to_browser[1], read_ = from_browser[0];
    const json target = Call("Target.createTarget", {{"url", "about:blank"}}, "");
    session_ = Call("Target.attachToTarget", {{"targetId", target["targetId"]}, {"flatten", true}}, "")["sessionId"];
    for (const char* domain : {"Runtime.enable", "Log.enable", "Page.enable"}) Call(domain, json::object());
    Call("Emulation.setDeviceMetricsOverride",
         {{"width", kWidth}, {"height", kHeight}, {"deviceScaleFactor", 1}, {"mobile", false}});
  }
  ~Browser() {
    ::close(write_), ::close(read_);
    ::kill(pid_, SIGTERM);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    fs::remove_all(profile_);
  }

  // Sends a command to the page (or the browser with session ""); returns its result.
  json Call(const std::string& method, const json& params, std::optional<std::string> session = std::nullopt) {
    const int id = ++last_id_;
    json message = {{"id", id}, {"method", method}, {"params", params}};
    const std::string s = session.value_or(session_);
    if (!s.empty()) message["sessionId"] = s;
    const std::string text = message.dump() + '\0';
    for (std::size_t done = 0; done < text.size();) {
      const ssize_t n = ::write(write_, text.data() + done, text.size() - done);
      if (n <= 0) throw std::runtime_error("Chromium closed the DevTools pipe");
      done += n;
    }
    for (;;) {
      const json reply = Next(60);
      if (reply.value("id", 0) != id) continue;
      if (reply.contains("error")) throw std::runtime_error(method + ": " + reply["error"].dump());
      return reply["result"];
    }
  }

  // The value of a JavaScript expression in the page (promises awaited).
  json Evaluate(const std::string& expression) {
    const json r = Call("Runtime.evaluate", {{"expression", expression}, {"returnByValue", true}, {"awaitPromise", true}});
    if (r.contains("exceptionDetails")) throw std::runtime_error(expression + ": " + r["exceptionDetails"].dump());
    return r["result"].value("value", json());
  }

  void Navigate(const fs::path& file) {
    loaded_ = false;
    Call("Page.navigate", {{"url", "file://" + fs::absolute(file).string()}});
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (!loaded_ && std::chrono::steady_clock::now() < deadline) Next(60);
    if (!loaded_) throw std::runtime_error("no load event for " + file.string());
  }

  // Waits up to `seconds` for the expression to be true, handling events meanwhile.
  bool WaitFor(const std::string& expression, double seconds) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    while (std::chrono::steady_clock::now() < deadline) {
      if (Evaluate(expression) == true) return true;
      ::usleep(200 * 1000);
    }
    return false;
  }

  void Screenshot(const fs::path& png) {
    const json r = Call("Page.captureScreenshot", {{"format", "png"}});
    const std::vector<unsigned char> bytes = DecodeBase64(r["data"].get<std::string>());
    WriteFileAtomic(png, std::string(bytes.begin(), bytes.end()));
  }

  // Console errors, uncaught exceptions and failed loads seen since the last call.
  std::vector<std::string> TakeErrors() { return std::exchange(errors_, {}); }

 private:
  json Next(int timeout_s) {
    for (;;) {
      const std::size_t end = buffer_.find('\0');
      if (end != std::string::npos) {
        json message = json::parse(buffer_.substr(0, end));
        buffer_.erase(0, end + 1);
        Observe(message);
        return message;
      }
      pollfd p{read_, POLLIN, 0};
      if (::poll(&p, 1, timeout_s * 1000) <= 0) throw std::runtime_error("Chromium did not answer in time");
      char chunk[65536];
      const ssize_t n = ::read(read_, chunk, sizeof(chunk));
      if (n <= 0) throw std::runtime_error("Chromium closed the DevTools pipe (see chromium.log)");
      buffer_.append(chunk, n);
    }
  }

  void Observe(const json& m) {
    const std::string method = m.value("method", "");
    const json& p = m.contains("params") ? m["params"] : json::object();
    if (method == "Page.loadEventFired") loaded_ = true;
    if (method == "Runtime.exceptionThrown") errors_.push_back("exception: " + p["exceptionDetails"].dump());
    if (method == "Runtime.consoleAPICalled" && (p.value("type", "") == "error" || p.value("type", "") == "assert")) {
      errors_.push_back("console." + p.value("type", "") + ": " + p["args"].dump());
    }
    if (method == "Log.entryAdded" && p["entry"].value("level", "") == "error") {
      errors_.push_back("log: " + p["entry"].value("text", "") + " " + p["entry"].value("url", ""));
    }
  }

  pid_t pid_ = -1;
  int write_ = -1, read_ = -1, last_id_ = 0;
  std::string session_, buffer_;
  fs::path profile_;
  bool loaded_ = false;
  std::vector<std::string> errors_;
};

// A column of ~4000 Gaussians (radius 0.3 m, 2 m tall, z up) striped in colour, at (1, 2, 0).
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

void WriteManifest(const fs::path& dir, const std::string& stage, const std::string& type, const json& extra) {
  json m = {{"format", "mavis-manifest"}, {"format_version", 2}, {"stage", stage}, {"type", type},
            {"key", std::string(64, 'a')}, {"timings", {{"seconds", 1.5}}},
            {"metrics", {{"psnr", 25.0}, {"ssim", 0.8}, {"gaussians", 4000}, {"test_views", 1}}}};
  m.update(extra);
  fs::create_directories(dir);
  WriteFileAtomic(dir / "manifest.json", m.dump(2));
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

  // Every check of one page: errors, images, links; returns the viewer pages it links to.
  std::vector<fs::path> CheckPage(Browser& browser, const fs::path& page, const std::string& screenshot) {
    browser.Navigate(page);
    EXPECT_TRUE(browser.WaitFor("document.readyState === 'complete'", 30)) << page;
    const json broken = browser.Evaluate(
        "[...document.images].filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.getAttribute('src'))");
    EXPECT_TRUE(broken.empty()) << page << ": images that do not decode: " << broken.dump();
    const json links = browser.Evaluate(
        "[...document.querySelectorAll('a[href], img[src], iframe[src], script[src], link[href]')]"
        ".map(e => e.getAttribute('href') ?? e.getAttribute('src'))");
    std::vector<fs::path> viewers;
    for (const json& l : links) {
      std::string link = l.get<std::string>();
      link = link.substr(0, link.find_first_of("#?"));
      if (link.empty()) continue;
      EXPECT_TRUE(link.find(':') == std::string::npos && link[0] != '/')
          << page << ": link '" << link << "' is not relative";
      const fs::path target = page.parent_path() / link;
      EXPECT_TRUE(fs::exists(target)) << page << ": broken link '" << link << "'";
      if (target.filename() == "index.html" && target.parent_path().parent_path().filename() == "viewer" &&
          std::find(viewers.begin(), viewers.end(), target.lexically_normal()) == viewers.end()) {
        viewers.push_back(target.lexically_normal());
      }
    }
    browser.Screenshot(out_ / screenshot);
    for (const std::string& e : browser.TakeErrors()) ADD_FAILURE() << page << ": " << e;
    return viewers;
  }

  // The viewer draws the model: ready, no errors, and enough pixels that are not background.
  void CheckViewer(Browser& browser, const fs::path& page, const std::string& screenshot) {
    CheckPage(browser, page, screenshot);
    const bool ready = browser.WaitFor("window.mavisViewer && window.mavisViewer.state !== 'loading'", 120);
    ASSERT_TRUE(ready) << page << ": the viewer did not finish loading";
    EXPECT_EQ(browser.Evaluate("window.mavisViewer.state"), "ready") << browser.Evaluate("window.mavisViewer.message");
    browser.Screenshot(out_ / screenshot);
    for (const std::string& e : browser.TakeErrors()) ADD_FAILURE() << page << ": " << e;
    const cv::Mat image = ReadImageChecked(out_ / screenshot, cv::IMREAD_COLOR);
    ASSERT_EQ(image.cols, kWidth);
    int drawn = 0;
    for (int y = 40; y < image.rows; ++y) {  // below the tool bar
      for (int x = 0; x < image.cols; ++x) {
        const cv::Vec3b p = image.at<cv::Vec3b>(y, x);  // BGR; the background is #202428
        if (std::abs(p[0] - 0x28) + std::abs(p[1] - 0x24) + std::abs(p[2] - 0x20) > 30) ++drawn;
      }
    }
    EXPECT_GT(drawn, image.cols * image.rows / 100) << page << ": the canvas stays empty (" << drawn
                                                    << " pixels drawn; " << (out_ / screenshot) << ")";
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
  CheckViewer(browser, work / "viewer" / "index.html", "viewer.png");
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
  WriteManifest(refine, "refine", "refine", {{"metrics", {{"corrections", corrections}}}});
  WriteFileAtomic(refine / "views" / "7.json", ViewSet().dump(2));
  WriteManifest(splat, "splat/7", "splat",
                {{"inputs", {{"refine", {{"stage", "refine"}, {"key", std::string(64, 'b')}}}}},
                 {"parameters", {{"instance", {{"id", 7}, {"class", "column"}}}}}});
  WriteGaussiansPly(splat / "model.ply", Column());
  cv::Mat render(60, 80, CV_8UC3, cv::Scalar(40, 120, 200));
  WriteImage(splat / "renders" / "000001.png", render);

  setenv("MAVIS_WEB_DIR", MAVIS_SOURCE_DIR "/web", /*overwrite=*/0);
  StageContext ctx;
  ctx.stage_id = "report";
  ctx.out_dir = work / "report";
  ctx.inputs = {{"triage", triage}, {"refine", refine}, {"splat/7", splat}};
  fs::create_directories(ctx.out_dir);
  RunReportStage(ctx);

  Browser browser(*chromium_, out_);
  const std::vector<fs::path> viewers = CheckPage(browser, ctx.out_dir / "index.html", "report.png");
  const std::string html = ReadTextFile(ctx.out_dir / "index.html");
  ASSERT_TRUE(fs::exists(ctx.out_dir / "refine_corrections.svg"));
  EXPECT_EQ(test::XmlError(ReadTextFile(ctx.out_dir / "refine_corrections.svg")), "");
  EXPECT_NE(html.find("triage_thumb_000005.jpg"), std::string::npos);
  EXPECT_NE(html.find("frame 5: relative sharpness 0.41 &lt; 0.6 &amp; &quot;blurred&quot;"), std::string::npos);
  ASSERT_EQ(viewers.size(), 1u) << "the report links one viewer per splat stage";
  CheckViewer(browser, viewers[0], "report_viewer.png");
}

}  // namespace
}  // namespace mavis
