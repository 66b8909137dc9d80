mavis_test(quality_test SOURCES niqe_test.cc triage_test.cc cli_test.cc DEPS mavis_quality)
