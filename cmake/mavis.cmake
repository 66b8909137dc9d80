# Helpers that keep every module's CMakeLists to a few lines.

# mavis_library(NAME [SOURCES ...] DEPS ...): library mavis_NAME, includes rooted at the repo.
# Without SOURCES it takes every .cc below the module folder, so parallel work on one
# module never edits the same list.
function(mavis_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS;PRIVATE_DEPS" ${ARGN})
  if(NOT ARG_SOURCES)
    file(GLOB_RECURSE ARG_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
  endif()
  add_library(mavis_${name} ${ARG_SOURCES})
  target_include_directories(mavis_${name} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(mavis_${name} PUBLIC ${ARG_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
endfunction()

# mavis_test(NAME SOURCES ... DEPS ... [LABELS ...] [TIMEOUT s]): a GoogleTest binary
# registered with ctest; tests that take more than a few seconds carry the label "slow".
function(mavis_test name)
  cmake_parse_arguments(ARG "" "TIMEOUT" "SOURCES;DEPS;LABELS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} mavis_test_main)
  target_compile_definitions(${name} PRIVATE
    MAVIS_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
    MAVIS_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    MAVIS_BINARY="${CMAKE_BINARY_DIR}/mavis")
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 300)
  endif()
  if(ASAN OR TSAN)
    math(EXPR ARG_TIMEOUT "${ARG_TIMEOUT} * 4")  # sanitised code runs a few times slower
  endif()
  if(NOT ARG_LABELS)
    set(ARG_LABELS unit)
  endif()
  add_test(NAME ${name} COMMAND ${name})
  # tests/main.cc exits 77 when a test was skipped (GTEST_SKIP): ctest then says so.
  set_tests_properties(${name} PROPERTIES LABELS "${ARG_LABELS}" TIMEOUT ${ARG_TIMEOUT} SKIP_RETURN_CODE 77)
endfunction()
