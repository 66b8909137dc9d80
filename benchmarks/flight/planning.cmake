# Planning and control benchmark: the paper's planning table (beside OMPL RRT* when
# libompl-dev is installed), random start/goal pairs, tracking error. Writes
# benchmarks/results/planning.json; run: build/benchmarks/flight/planning_benchmark.
find_package(ompl QUIET)
add_executable(planning_benchmark ${CMAKE_CURRENT_LIST_DIR}/planning_benchmark.cc)
target_link_libraries(planning_benchmark PRIVATE mavis_flight nlohmann_json::nlohmann_json)
target_compile_definitions(planning_benchmark PRIVATE MAVIS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
if(OMPL_FOUND)
  target_include_directories(planning_benchmark SYSTEM PRIVATE ${OMPL_INCLUDE_DIRS})
  target_link_libraries(planning_benchmark PRIVATE ${OMPL_LIBRARIES})
  target_compile_definitions(planning_benchmark PRIVATE MAVIS_HAVE_OMPL=1)
endif()
