# capture_benchmark: LiDAR rays/s on one core, blurred camera frames/s on two, the paper survey.
# Writes benchmarks/results/capture.json; run: build/benchmarks/capture/capture_benchmark [--survey].
add_executable(capture_benchmark ${CMAKE_CURRENT_LIST_DIR}/capture_benchmark.cc)
target_link_libraries(capture_benchmark PRIVATE mavis_capture mavis_datasets nlohmann_json::nlohmann_json)
target_compile_definitions(capture_benchmark PRIVATE MAVIS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
