# Pose refinement (the refine stage): features, matching, triangulation, Ceres bundle
# adjustment on SuiteSparse, per-instance view sets. Ceres and Embree stay private.
find_package(Ceres REQUIRED)
find_package(embree 3 REQUIRED)
mavis_library(recon
  DEPS mavis_datasets mavis_core opencv_features2d opencv_calib3d
  PRIVATE_DEPS Ceres::ceres embree TBB::tbb)
