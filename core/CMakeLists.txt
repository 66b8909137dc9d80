mavis_library(core
  SOURCES camera.cc fs.cc hash.cc image.cc log.cc parallel.cc ply.cc stats.cc
  DEPS Eigen3::Eigen spdlog::spdlog opencv_core opencv_imgcodecs nlohmann_json::nlohmann_json Threads::Threads
  PRIVATE_DEPS OpenSSL::Crypto TBB::tbb)
