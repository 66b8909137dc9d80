# End-to-end refinement benchmark: synthetic orbit (and a capture log when given), JSON out.
add_executable(recon_benchmark recon_benchmark.cc)
target_link_libraries(recon_benchmark PRIVATE mavis_recon CLI11::CLI11)
