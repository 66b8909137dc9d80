mavis_test(pipeline_engine_test SOURCES engine_test.cc config_test.cc batch_test.cc code_identity_test.cc DEPS mavis_pipeline)
# Its own main(): the binary doubles as the `mavis stage-run` the fake cluster calls.
add_executable(pipeline_slurm_test slurm_test.cc)
target_link_libraries(pipeline_slurm_test PRIVATE mavis_pipeline GTest::gtest)
add_test(NAME pipeline_slurm_test COMMAND pipeline_slurm_test)
set_tests_properties(pipeline_slurm_test PROPERTIES LABELS unit TIMEOUT 120)
