# splatting_benchmark: forward/backward rasteriser and training-step throughput on fixed scenes.
add_executable(splatting_benchmark splatting_benchmark.cc)
target_link_libraries(splatting_benchmark PRIVATE mavis_splatting benchmark::benchmark)
