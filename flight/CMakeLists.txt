# PCL is linked here but included only in flight/perception/*.cc, never in headers. Never define
# PCL_NO_PRECOMPILE in a source of this library: its template instantiations, compiled with our
# -march (32-byte Eigen alignment), then replace libpcl's for every object linked with it, and
# libpcl frees what they allocated (segment's RANSAC aborted with "double free or corruption").
# Executables that want PCL's templates built with our flags (benchmarks) may.
find_package(PCL 1.13 REQUIRED COMPONENTS common kdtree search sample_consensus segmentation features filters)
mavis_library(flight
  DEPS mavis_datasets mavis_core
  PRIVATE_DEPS ${PCL_LIBRARIES})
target_include_directories(mavis_flight SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(mavis_flight PRIVATE ${PCL_DEFINITIONS})
# Planning, control and mission keep their own additions.
include(${CMAKE_CURRENT_SOURCE_DIR}/planning.cmake)
