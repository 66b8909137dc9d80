# The report and the viewer in headless Chromium (label browser; docs/pipeline.md). Skips, and
# says so, without Chromium; screenshots and chromium.log go to output/ of this build folder.
find_package(EXPAT REQUIRED)  # tests/xml_check.h
mavis_test(browser_test SOURCES browser_test.cc DEPS mavis_pipeline EXPAT::EXPAT LABELS browser TIMEOUT 600)
add_dependencies(browser_test mavis_cli)
target_compile_definitions(browser_test PRIVATE MAVIS_BROWSER_OUT="${CMAKE_CURRENT_BINARY_DIR}/output")
# The demo's own report, on the work folder demo_test leaves (a fixture: runs after it).
mavis_test(demo_report_test SOURCES demo_report_test.cc DEPS mavis_core LABELS "browser;slow" TIMEOUT 600)
target_compile_definitions(demo_report_test PRIVATE MAVIS_BROWSER_OUT="${CMAKE_CURRENT_BINARY_DIR}/output")
set_tests_properties(demo_report_test PROPERTIES FIXTURES_REQUIRED demo_work)
