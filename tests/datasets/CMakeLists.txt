# Formats (TUM, COLMAP, nerfstudio, capture log) and sites each keep their own list.
include(${CMAKE_CURRENT_SOURCE_DIR}/formats.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/site.cmake)
