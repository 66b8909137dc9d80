mavis_library(splatting
  DEPS mavis_datasets mavis_core opencv_imgproc TBB::tbb)
# The rasteriser's pixel loops carry `#pragma omp simd` (reductions over a tile's pixels);
# -fopenmp-simd honours them without pulling in the OpenMP runtime.
target_compile_options(mavis_splatting PRIVATE -fopenmp-simd)
