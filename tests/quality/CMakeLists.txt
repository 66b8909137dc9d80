mavis_test(quality_test SOURCES niqe_test.cc triage_test.cc DEPS mavis_quality)
# Runs the built `mavis` binary.
mavis_test(quality_cli_test SOURCES cli_test.cc DEPS mavis_quality)
add_dependencies(quality_cli_test mavis_cli)
