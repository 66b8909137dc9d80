# Format tests (TUM, capture log, clouds, COLMAP, nerfstudio, import/export, S3DIS); included by CMakeLists.txt.
mavis_test(tum_test SOURCES tum_test.cc DEPS mavis_datasets)
mavis_test(capture_log_test SOURCES capture_log_test.cc DEPS mavis_datasets)
mavis_test(cloud_test SOURCES cloud_test.cc DEPS mavis_datasets)
mavis_test(colmap_test SOURCES colmap_test.cc DEPS mavis_datasets)
mavis_test(nerfstudio_test SOURCES nerfstudio_test.cc DEPS mavis_datasets)
mavis_test(formats_test SOURCES formats_test.cc DEPS mavis_datasets)
mavis_test(import_test SOURCES import_test.cc DEPS mavis_datasets)
mavis_test(s3dis_test SOURCES s3dis_test.cc DEPS mavis_datasets)
# Runs the built `mavis` binary.
mavis_test(formats_cli_test SOURCES formats_cli_test.cc DEPS mavis_datasets)
add_dependencies(formats_cli_test mavis_cli)
