# libpng and libjpeg (which OpenCV decodes with; Debian's libopencv-dev brings their -dev
# packages) check images from outside with error handlers that do not print: image_checked.cc.
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)
find_package(ZLIB REQUIRED)
mavis_library(core
  SOURCES camera.cc fs.cc hash.cc image.cc image_checked.cc log.cc markup.cc parallel.cc ply.cc stats.cc
  DEPS Eigen3::Eigen spdlog::spdlog opencv_core opencv_imgcodecs nlohmann_json::nlohmann_json Threads::Threads
  PRIVATE_DEPS OpenSSL::Crypto TBB::tbb PNG::PNG JPEG::JPEG ZLIB::ZLIB)
