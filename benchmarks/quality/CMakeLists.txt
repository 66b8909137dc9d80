add_executable(quality_bench quality_bench.cc)
target_link_libraries(quality_bench PRIVATE mavis_quality benchmark::benchmark)
target_compile_definitions(quality_bench PRIVATE MAVIS_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
