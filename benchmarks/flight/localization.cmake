# Localisation benchmark: site → survey map → orbit log → `RunLocalization` (APE, × real time).
# Writes benchmarks/results/localization.json; run: build/benchmarks/flight/localization_benchmark.
add_executable(localization_benchmark ${CMAKE_CURRENT_LIST_DIR}/localization_benchmark.cc)
target_link_libraries(localization_benchmark PRIVATE mavis_flight nlohmann_json::nlohmann_json)
target_compile_definitions(localization_benchmark PRIVATE MAVIS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# VGICP against PCL's GeneralizedIterativeClosestPoint on 20 seeded scan/map pairs of `small`.
# Writes benchmarks/results/vgicp.json; run: build/benchmarks/flight/vgicp_benchmark. PCL only here.
find_package(PCL 1.13 REQUIRED COMPONENTS common kdtree search filters registration)
add_executable(vgicp_benchmark ${CMAKE_CURRENT_LIST_DIR}/vgicp_benchmark.cc)
target_link_libraries(vgicp_benchmark PRIVATE mavis_flight mavis_capture mavis_datasets nlohmann_json::nlohmann_json ${PCL_LIBRARIES})
target_include_directories(vgicp_benchmark SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
# As perception_benchmark: PCL's templates compiled here (the prebuilt PCL is not built with our -march).
target_compile_definitions(vgicp_benchmark PRIVATE MAVIS_SOURCE_DIR="${PROJECT_SOURCE_DIR}" ${PCL_DEFINITIONS} PCL_NO_PRECOMPILE)
# Global relocalisation (flight/localization/relocalize.h) from 100 seeded kidnapped starts in `paper`.
# Writes benchmarks/results/relocalize.json; run: build/benchmarks/flight/relocalize_benchmark.
add_executable(relocalize_benchmark ${CMAKE_CURRENT_LIST_DIR}/relocalize_benchmark.cc)
target_link_libraries(relocalize_benchmark PRIVATE mavis_flight mavis_capture mavis_datasets nlohmann_json::nlohmann_json)
target_compile_definitions(relocalize_benchmark PRIVATE MAVIS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
