# Every apps/*_commands.cc registers its subcommands itself (MAVIS_COMMAND), so adding a
# command is adding a file; they are compiled into the executable so registration is kept.
file(GLOB MAVIS_COMMAND_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_commands.cc)
add_executable(mavis_cli main.cc ${MAVIS_COMMAND_SOURCES})
set_target_properties(mavis_cli PROPERTIES OUTPUT_NAME mavis RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_compile_definitions(mavis_cli PRIVATE MAVIS_VERSION="${PROJECT_VERSION}")
# Link every module library that exists.
foreach(module core datasets capture quality recon splatting flight pipeline)
  if(TARGET mavis_${module})
    target_link_libraries(mavis_cli PRIVATE mavis_${module})
  endif()
endforeach()
target_link_libraries(mavis_cli PRIVATE CLI11::CLI11)
