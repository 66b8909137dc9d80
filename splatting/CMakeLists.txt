mavis_library(splatting
  DEPS mavis_capture mavis_datasets mavis_core opencv_imgproc TBB::tbb)
# The rasteriser's pixel loops carry `#pragma omp simd`; -fopenmp-simd honours them without
# pulling in the OpenMP runtime. -fno-trapping-math: GCC 12 will not if-convert the selects of
# those loops (min/max, `cond ? a : b`) while FP exceptions must be preserved, so without it no
# pixel loop vectorises (checked with -fopt-info-vec); -fno-math-errno lets sqrt vectorise
# (Adam). Nothing here reads FP exception flags or errno.
target_compile_options(mavis_splatting PRIVATE -fopenmp-simd -fno-trapping-math -fno-math-errno)
