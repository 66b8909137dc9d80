# Localisation benchmark: site → survey map → orbit log → `RunLocalization` (APE, × real time).
# Writes benchmarks/results/localization.json; run: build/benchmarks/flight/localization_benchmark.
add_executable(localization_benchmark ${CMAKE_CURRENT_LIST_DIR}/localization_benchmark.cc)
target_link_libraries(localization_benchmark PRIVATE mavis_flight nlohmann_json::nlohmann_json)
target_compile_definitions(localization_benchmark PRIVATE MAVIS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
