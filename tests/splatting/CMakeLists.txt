mavis_test(splatting_test
  SOURCES rasterizer_test.cc loss_test.cc gaussians_test.cc trainer_test.cc data_test.cc
  DEPS mavis_splatting)
# Runs the built `mavis` binary on a tiny capture log.
mavis_test(splatting_cli_test SOURCES splat_cli_test.cc DEPS mavis_splatting)
add_dependencies(splatting_cli_test mavis_cli)
