# Google Benchmark kernels and end-to-end benchmark drivers, one folder per module that has
# compiled ones (benchmarks/pipeline holds scripts only). Results go to benchmarks/results/*.json
# (see benchmarks/README.md).
foreach(module capture quality recon splatting flight)
  add_subdirectory(${module})
endforeach()
