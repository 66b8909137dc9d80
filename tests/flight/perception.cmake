# Perception (segment stage): CSF mechanisms, segmentation of a synthetic hall, robustness.
mavis_test(perception_csf_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/perception_csf_test.cc DEPS mavis_flight)
mavis_test(perception_segment_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/perception_segment_test.cc DEPS mavis_flight)
# Runs the built `mavis` binary.
mavis_test(perception_cli_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/perception_cli_test.cc DEPS mavis_core)
add_dependencies(perception_cli_test mavis_cli)
