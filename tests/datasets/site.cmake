# Sites, materials and mesh sampling (datasets/site*, materials, mesh_sampling).
mavis_test(site_test
  SOURCES ${CMAKE_CURRENT_LIST_DIR}/site_generator_test.cc ${CMAKE_CURRENT_LIST_DIR}/site_io_test.cc
          ${CMAKE_CURRENT_LIST_DIR}/site_materials_test.cc ${CMAKE_CURRENT_LIST_DIR}/site_sampling_test.cc
  DEPS mavis_datasets opencv_features2d)
