# Perception and planning/control each keep their own list.
include(${CMAKE_CURRENT_SOURCE_DIR}/perception.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/planning.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/localization.cmake)
