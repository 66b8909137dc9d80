mavis_library(datasets
  DEPS mavis_core opencv_imgproc opencv_calib3d)
