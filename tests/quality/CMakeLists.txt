# expat (tests/xml_check.h): the SVG figures must be well-formed XML.
find_package(EXPAT REQUIRED)
mavis_test(quality_test SOURCES niqe_test.cc triage_test.cc DEPS mavis_quality EXPAT::EXPAT)
# Runs the built `mavis` binary.
mavis_test(quality_cli_test SOURCES cli_test.cc DEPS mavis_quality)
add_dependencies(quality_cli_test mavis_cli)
