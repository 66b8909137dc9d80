# Simulated sensors: EGL/OpenGL camera, Embree LiDAR, MEMS IMU, scripted flights and the survey.
find_package(embree 3 REQUIRED)
find_package(OpenGL REQUIRED COMPONENTS EGL OpenGL)
mavis_library(capture
  DEPS mavis_datasets mavis_core opencv_imgproc
  PRIVATE_DEPS embree OpenGL::EGL OpenGL::OpenGL TBB::tbb)
