mavis_test(splatting_test
  SOURCES rasterizer_test.cc loss_test.cc gaussians_test.cc trainer_test.cc data_test.cc
  DEPS mavis_splatting)
