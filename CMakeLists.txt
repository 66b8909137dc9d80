cmake_minimum_required(VERSION 3.22)
project(mavis VERSION 0.1.0 LANGUAGES C CXX)

# Release unless asked otherwise: the pipeline is compute-bound and tests run optimised.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

option(MAVIS_NATIVE "Tune for this CPU (-march=native) instead of x86-64-v3" OFF)
option(ASAN "Build with AddressSanitizer and UBSan" OFF)
option(TSAN "Build with ThreadSanitizer (docs/testing.md)" OFF)
option(MAVIS_BENCHMARKS "Build Google Benchmark kernels" ON)
option(MAVIS_FUZZ "Build only the libFuzzer targets of tests/fuzz (clang; docs/fuzzing.md)" OFF)

# Modules may only include from modules below them in the layer list (DESIGN.md).
set_property(GLOBAL PROPERTY GLOBAL_DEPENDS_NO_CYCLES ON)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  # Paths below the source tree hashed relative to it, and the build folder left out of the
  # hash of -g builds (the sanitizer ones): a fresh clone in another folder (CI) reuses what
  # this one compiled.
  set(MAVIS_CCACHE ${CMAKE_COMMAND} -E env CCACHE_BASEDIR=${PROJECT_SOURCE_DIR} CCACHE_NOHASHDIR=true
      ${CCACHE_PROGRAM})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${MAVIS_CCACHE})
  set(CMAKE_C_COMPILER_LAUNCHER ${MAVIS_CCACHE})
endif()

if(MAVIS_NATIVE)
  add_compile_options(-march=native)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  add_compile_options(-march=x86-64-v3)
endif()
add_compile_options(-Wall -Wextra)
if(ASAN)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(TSAN)
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
find_package(nlohmann_json 3 REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(TBB REQUIRED)
find_package(GTest REQUIRED)

include(cmake/mavis.cmake)
enable_testing()

# A fuzz build compiles just the parsers, instrumented, into tests/fuzz (no PCL, Ceres, EGL).
if(MAVIS_FUZZ)
  add_subdirectory(tests/fuzz)
  return()
endif()

# Layer order (DESIGN.md): each module links only modules listed before it.
foreach(module core datasets capture quality recon splatting flight pipeline apps)
  add_subdirectory(${module})
endforeach()
add_subdirectory(tests)
if(MAVIS_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(benchmarks)
endif()
