// The demo's own report in headless Chromium: run after demo_test (ctest fixture), on the work
// folder it leaves. No console error, every figure decodes, every link resolves, and the viewer
// draws the column model. Screenshots: demo_report.png, demo_viewer.png in MAVIS_BROWSER_OUT.
#include <filesystem>

#include <gtest/gtest.h>

#include "tests/browser/chromium.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

TEST(DemoReport, OpensCleanlyAndItsViewerDrawsTheColumn) {
  const std::optional<fs::path> chromium = test::FindChromium();
  if (!chromium) GTEST_SKIP() << "Chromium not found (install Debian's chromium or set MAVIS_CHROMIUM)";
  // demo_test's work folder; the newest report result in it.
  const fs::path reports = fs::temp_directory_path() / "mavis_demo_test" / "report";
  if (!fs::is_directory(reports)) GTEST_SKIP() << reports << " is absent (run demo_test first)";
  fs::path page;
  fs::file_time_type newest = fs::file_time_type::min();
  for (const auto& e : fs::directory_iterator(reports)) {
    if (fs::exists(e.path() / "index.html") && fs::last_write_time(e.path() / "index.html") > newest)
      page = e.path() / "index.html", newest = fs::last_write_time(page);
  }
  ASSERT_FALSE(page.empty()) << "no report in " << reports;
  const fs::path out = MAVIS_BROWSER_OUT;
  fs::create_directories(out);
  test::Browser browser(*chromium, out);
  const std::vector<fs::path> viewers = test::CheckPage(browser, page, out, "demo_report.png");
  ASSERT_EQ(viewers.size(), 1u) << "the demo models one column";
  test::CheckViewer(browser, viewers[0], out, "demo_viewer.png");
}

}  // namespace
}  // namespace mavis
