# libFuzzer targets, one per parser (docs/fuzzing.md). Configured by the top-level project with
# -DMAVIS_FUZZ=ON and clang (`make fuzz`); only the parser sources below are compiled, with
# ASan, UBSan and fuzzer coverage, so PCL, Ceres, Embree and EGL are not needed.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "MAVIS_FUZZ needs clang (libFuzzer), e.g. -DCMAKE_CXX_COMPILER=clang++-16")
endif()

set(MAVIS_FUZZ_SANITIZERS "address,undefined" CACHE STRING "Sanitizers for the fuzz build")
set(fuzz_compile -fsanitize=fuzzer-no-link,${MAVIS_FUZZ_SANITIZERS} -fno-sanitize-recover=all
    -fno-omit-frame-pointer -g -O1)

# The parsers and what they need, instrumented; one static library so each target links only
# the objects it uses.
set(src ${PROJECT_SOURCE_DIR})
set(MAVIS_FUZZ_NIQE_DEFAULT_CC ${CMAKE_CURRENT_BINARY_DIR}/niqe_default_model.cc)
add_custom_command(
  OUTPUT ${MAVIS_FUZZ_NIQE_DEFAULT_CC}
  COMMAND ${CMAKE_COMMAND} -DIN=${src}/quality/models/mavis_default.yml -DOUT=${MAVIS_FUZZ_NIQE_DEFAULT_CC}
          -P ${src}/quality/models/embed.cmake
  DEPENDS ${src}/quality/models/embed.cmake
  COMMENT "Embedding the default NIQE model (fuzz build)")
# Whole modules by glob (so files others add keep linking); splatting/trainer.cc is compiled by
# the checkpoint target itself (its reader is file-local), and of pipeline/ only config.cc, as
# the rest wraps every module (PCL, Ceres) in stages.
file(GLOB fuzz_sources CONFIGURE_DEPENDS ${src}/core/*.cc ${src}/datasets/*.cc ${src}/quality/*.cc ${src}/splatting/*.cc)
list(REMOVE_ITEM fuzz_sources ${src}/splatting/trainer.cc)
add_library(mavis_fuzz_parsers STATIC ${fuzz_sources} ${src}/pipeline/config.cc ${MAVIS_FUZZ_NIQE_DEFAULT_CC})
target_include_directories(mavis_fuzz_parsers PUBLIC ${src})
target_compile_options(mavis_fuzz_parsers PUBLIC ${fuzz_compile} PRIVATE -fopenmp-simd)
target_link_libraries(mavis_fuzz_parsers PUBLIC
  Eigen3::Eigen spdlog::spdlog nlohmann_json::nlohmann_json yaml-cpp OpenSSL::Crypto TBB::tbb Threads::Threads
  opencv_core opencv_imgproc opencv_imgcodecs)
# core/image_checked.cc checks images with libpng and libjpeg directly.
find_package(PNG QUIET)
find_package(JPEG QUIET)
foreach(lib PNG::PNG JPEG::JPEG)
  if(TARGET ${lib})
    target_link_libraries(mavis_fuzz_parsers PUBLIC ${lib})
  endif()
endforeach()

set(MAVIS_FUZZ_TARGETS)
function(mavis_fuzzer name)
  add_executable(fuzz_${name} ${name}_fuzzer.cc)
  target_link_libraries(fuzz_${name} PRIVATE mavis_fuzz_parsers)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer,${MAVIS_FUZZ_SANITIZERS})
  set_property(GLOBAL APPEND PROPERTY MAVIS_FUZZ_TARGETS fuzz_${name})
endfunction()

mavis_fuzzer(ply)               # core/ply: any PLY, ascii and binary
mavis_fuzzer(point_cloud)       # datasets/point_cloud: .ply and .pcd clouds
mavis_fuzzer(tum)               # datasets/tum
mavis_fuzzer(colmap_text)       # datasets/colmap: cameras/images/points3D.txt
mavis_fuzzer(colmap_binary)     # datasets/colmap: cameras/images/points3D.bin
mavis_fuzzer(nerfstudio)        # datasets/nerfstudio: transforms.json
mavis_fuzzer(capture_log)       # datasets/capture_log: capture.json, frames.csv, poses, imu.csv, sparse.ply
mavis_fuzzer(config)            # pipeline/config: batch YAML and JSON
mavis_fuzzer(niqe_model)        # quality/niqe: OpenCV YAML model
mavis_fuzzer(splat_checkpoint)  # splatting/trainer: checkpoint.bin
mavis_fuzzer(splat_ply)         # splatting/gaussians: Inria 3DGS PLY
mavis_fuzzer(s3dis)             # datasets/s3dis: lines of an annotation file

get_property(all_targets GLOBAL PROPERTY MAVIS_FUZZ_TARGETS)
add_custom_target(fuzzers DEPENDS ${all_targets})
