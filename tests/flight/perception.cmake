# Perception (segment stage): CSF mechanisms, segmentation of a synthetic hall and of the random
# preset case by case, robustness.
mavis_test(perception_csf_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/perception_csf_test.cc DEPS mavis_flight)
mavis_test(perception_segment_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/perception_segment_test.cc DEPS mavis_flight)
# Runs the built `mavis` binary.
mavis_test(perception_cli_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/perception_cli_test.cc DEPS mavis_core)
add_dependencies(perception_cli_test mavis_cli)
mavis_test(perception_random_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/perception_random_test.cc DEPS mavis_flight)
