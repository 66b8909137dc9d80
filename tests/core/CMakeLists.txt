find_package(EXPAT REQUIRED)  # tests/xml_check.h: the charts must be well-formed XML
mavis_test(core_test
  SOURCES camera_test.cc ply_test.cc fs_test.cc stats_test.cc image_test.cc voxel_test.cc markup_test.cc parallel_test.cc
  DEPS mavis_core EXPAT::EXPAT TBB::tbb)
