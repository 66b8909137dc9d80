# The report and the viewer in headless Chromium (label browser; docs/pipeline.md). Skips, and
# says so, without Chromium; screenshots and chromium.log go to output/ of this build folder.
find_package(EXPAT REQUIRED)  # tests/xml_check.h
mavis_test(browser_test SOURCES browser_test.cc DEPS mavis_pipeline EXPAT::EXPAT LABELS browser TIMEOUT 600)
add_dependencies(browser_test mavis_cli)
target_compile_definitions(browser_test PRIVATE MAVIS_BROWSER_OUT="${CMAKE_CURRENT_BINARY_DIR}/output")
