# perception_benchmark: segment-stage metrics on the paper preset beside PCL's PMF, and speed.
find_package(PCL 1.13 REQUIRED COMPONENTS common kdtree search filters segmentation)
add_executable(perception_benchmark ${CMAKE_CURRENT_SOURCE_DIR}/perception_benchmark.cc)
target_link_libraries(perception_benchmark PRIVATE mavis_flight mavis_datasets ${PCL_LIBRARIES})
target_include_directories(perception_benchmark SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
# Every PCL template in this file compiled here: clouds PCL allocates are freed by our code,
# and the prebuilt PCL is not built with our -march (Eigen alignment must agree).
target_compile_definitions(perception_benchmark PRIVATE ${PCL_DEFINITIONS} PCL_NO_PRECOMPILE)
