mavis_test(pipeline_engine_test SOURCES engine_test.cc config_test.cc DEPS mavis_pipeline)
