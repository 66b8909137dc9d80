// main() of every test binary: a run that skipped tests (GTEST_SKIP: no EGL, no ../shared) exits
// 77, which ctest reports as skipped rather than passed; with MAVIS_REQUIRE_ALL_TESTS=1 (CI,
// where every test is expected to run) a skip fails the binary instead.
#include <cstdio>
#include <cstdlib>
#include <string>

#include <gtest/gtest.h>

int main(int argc, char** argv) {
  testing::InitGoogleTest(&argc, argv);
  const int rc = RUN_ALL_TESTS();
  const int skipped = testing::UnitTest::GetInstance()->skipped_test_count();
  if (rc != 0 || skipped == 0) return rc;
  const char* require = std::getenv("MAVIS_REQUIRE_ALL_TESTS");
  const bool required = require != nullptr && std::string(require) == "1";
  std::printf("%d test(s) skipped%s\n", skipped,
              required ? ": MAVIS_REQUIRE_ALL_TESTS=1 expects every test to run, so this binary fails" : "");
  return required ? 1 : 77;
}
