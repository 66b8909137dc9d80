find_package(Ceres REQUIRED)
mavis_test(recon_geometry_test
  SOURCES triangulation_test.cc bundle_adjustment_test.cc matching_test.cc
  DEPS mavis_recon Ceres::ceres)
mavis_test(recon_refine_test
  SOURCES refine_test.cc
  DEPS mavis_recon
  LABELS slow TIMEOUT 120)
