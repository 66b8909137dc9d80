# Google Benchmark kernels and end-to-end benchmark drivers, one folder per module.
# Results go to benchmarks/results/*.json (see benchmarks/README.md).
foreach(module core datasets capture quality recon splatting flight pipeline)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
