# The main() of every mavis_test binary: skipped tests show as skipped in ctest, not passed.
add_library(mavis_test_main STATIC main.cc)
target_link_libraries(mavis_test_main PUBLIC GTest::gtest)

# Every folder and list is required: a missing one fails the configure, never drops its tests.
foreach(module core datasets capture quality recon splatting flight pipeline e2e browser)
  add_subdirectory(${module})
endforeach()
