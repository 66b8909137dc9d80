mavis_test(capture_test
  SOURCES renderer_test.cc lidar_test.cc imu_test.cc trajectory_test.cc paths_test.cc rig_test.cc
  DEPS mavis_capture)
# The sensors on the generated `small` site (renders, a short orbit log, a survey).
mavis_test(capture_site_test
  SOURCES site_capture_test.cc
  DEPS mavis_capture opencv_features2d
  LABELS slow
  TIMEOUT 300)
