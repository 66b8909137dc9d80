# PCL is linked here but included only in flight/perception/*.cc, never in headers.
find_package(PCL 1.13 REQUIRED COMPONENTS common kdtree search sample_consensus segmentation features filters)
mavis_library(flight
  DEPS mavis_datasets mavis_core
  PRIVATE_DEPS ${PCL_LIBRARIES})
target_include_directories(mavis_flight SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(mavis_flight PRIVATE ${PCL_DEFINITIONS})
# Planning, control and mission keep their own additions.
include(${CMAKE_CURRENT_SOURCE_DIR}/planning.cmake)
