// Headless Chromium driven over the DevTools protocol on a pipe (--remote-debugging-pipe:
// NUL-terminated JSON on fds 3/4), and the checks every page the project writes must pass: no
// console error or uncaught exception, every image decodes, every link relative and resolving;
// for a viewer page, a canvas that does not stay background. Screenshots go to `out_dir`.
#pragma once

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
#include <string>
#include <vector>

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/fs.h"
#include "core/hash.h"
#include "core/image.h"

namespace mavis::test {
namespace fs = std::filesystem;
using nlohmann::json;

inline constexpr int kWidth = 1024, kHeight = 768;

inline std::optional<fs::path> FindChromium() {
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


// Headless Chromium with one page, spoken to over the DevTools protocol on a pipe.
class Browser {
 public:
  Browser(const fs::path& chromium, const fs::path& out_dir) {
    int to_browser[2], from_browser[2];
    if (::pipe(to_browser) != 0 || ::pipe(from_browser) != 0) throw std::runtime_error("pipe failed");
    // A fresh profile per browser: a previous one's helper processes may still be writing theirs.
    static int browsers = 0;
    profile_ = out_dir / fmt::format("profile-{}-{}", ::getpid(), ++browsers);
    RemoveProfile();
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
    RemoveProfile();
  }

  // Never throws (a destructor calls it): Chromium's helper processes outlive the browser
  // process for a moment and may still create files in the profile, so it tries for up to 5 s.
  void RemoveProfile() noexcept {
    for (int attempt = 0; attempt < 50; ++attempt) {
      std::error_code error;
      fs::remove_all(profile_, error);
      if (!error) return;
      ::usleep(100000);
    }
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
      // Generous: a page decoding a large model keeps the main thread busy (SwiftShader, a loaded machine).
      const json reply = Next(240);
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
    WriteFileAtomic(png, Base64Decode(r["data"].get<std::string>()));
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
// Every check of one page: errors, images, links; returns the viewer pages it links to.
inline std::vector<fs::path> CheckPage(Browser& browser, const fs::path& page, const fs::path& out_dir,
                                     const std::string& screenshot) {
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
  browser.Screenshot(out_dir / screenshot);
  for (const std::string& e : browser.TakeErrors()) ADD_FAILURE() << page << ": " << e;
  return viewers;
}

// The viewer draws the model: ready, no errors, and enough pixels that are not background.
inline void CheckViewer(Browser& browser, const fs::path& page, const fs::path& out_dir, const std::string& screenshot) {
  CheckPage(browser, page, out_dir, screenshot);
  const bool ready = browser.WaitFor("window.mavisViewer && window.mavisViewer.state !== 'loading'", 120);
  ASSERT_TRUE(ready) << page << ": the viewer did not finish loading";
  EXPECT_EQ(browser.Evaluate("window.mavisViewer.state"), "ready") << browser.Evaluate("window.mavisViewer.message");
  browser.Screenshot(out_dir / screenshot);
  for (const std::string& e : browser.TakeErrors()) ADD_FAILURE() << page << ": " << e;
  const cv::Mat image = ReadImageChecked(out_dir / screenshot, cv::IMREAD_COLOR);
  ASSERT_EQ(image.cols, kWidth);
  int drawn = 0;
  for (int y = 40; y < image.rows; ++y) {  // below the tool bar
    for (int x = 0; x < image.cols; ++x) {
      const cv::Vec3b p = image.at<cv::Vec3b>(y, x);  // BGR; the background is #202428
      if (std::abs(p[0] - 0x28) + std::abs(p[1] - 0x24) + std::abs(p[2] - 0x20) > 30) ++drawn;
    }
  }
  EXPECT_GT(drawn, image.cols * image.rows / 100) << page << ": the canvas stays empty (" << drawn
                                                  << " pixels drawn; " << (out_dir / screenshot) << ")";
}

}  // namespace mavis::test
