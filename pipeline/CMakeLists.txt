mavis_library(pipeline DEPS mavis_core nlohmann_json::nlohmann_json PRIVATE_DEPS yaml-cpp)
# The stage types wrap every module below this one.
foreach(module datasets capture quality recon splatting flight)
  if(TARGET mavis_${module})
    target_link_libraries(mavis_pipeline PUBLIC mavis_${module})
  endif()
endforeach()
# Planning, control and mission: the `fly` mission flies the simulated sensors of capture/.
target_link_libraries(mavis_flight PUBLIC mavis_capture)

# The code identity of every stage (pipeline/code_identity.h), regenerated whenever a file of a
# code unit changes; CONFIGURE_DEPENDS re-globs so a new file is covered too.
set(MAVIS_CODE_UNIT_DIRS core datasets capture quality recon splatting flight)
set(MAVIS_CODE_UNIT_FILES "")
foreach(dir ${MAVIS_CODE_UNIT_DIRS})
  file(GLOB_RECURSE files CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/${dir}/*)
  list(APPEND MAVIS_CODE_UNIT_FILES ${files})
endforeach()
list(APPEND MAVIS_CODE_UNIT_FILES ${CMAKE_CURRENT_SOURCE_DIR}/stages.cc ${CMAKE_CURRENT_SOURCE_DIR}/options.cc
     ${CMAKE_CURRENT_SOURCE_DIR}/options.h ${CMAKE_CURRENT_SOURCE_DIR}/report.cc ${CMAKE_CURRENT_SOURCE_DIR}/report.h
     ${CMAKE_CURRENT_SOURCE_DIR}/figures.cc ${CMAKE_CURRENT_SOURCE_DIR}/figures.h
     ${PROJECT_SOURCE_DIR}/web/dist/viewer.js)
set(MAVIS_CODE_UNITS_CC ${CMAKE_CURRENT_BINARY_DIR}/code_units.cc)
add_custom_command(
  OUTPUT ${MAVIS_CODE_UNITS_CC}
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DOUT=${MAVIS_CODE_UNITS_CC}
          -P ${PROJECT_SOURCE_DIR}/cmake/code_identity.cmake
  DEPENDS ${MAVIS_CODE_UNIT_FILES} ${PROJECT_SOURCE_DIR}/cmake/code_identity.cmake
  COMMENT "Hashing the code units for the stage cache keys")
target_sources(mavis_pipeline PRIVATE ${MAVIS_CODE_UNITS_CC})
