# End-to-end tests run the built `mavis` binary.
mavis_test(cli_test SOURCES cli_test.cc DEPS mavis_core)
add_dependencies(cli_test mavis_cli)
mavis_test(demo_test SOURCES demo_test.cc DEPS mavis_core LABELS slow TIMEOUT 1800)
add_dependencies(demo_test mavis_cli)
set_tests_properties(demo_test PROPERTIES FIXTURES_SETUP demo_work)  # demo_report_test opens its report
mavis_test(post_flight_test SOURCES post_flight_test.cc DEPS mavis_core LABELS slow TIMEOUT 900)
add_dependencies(post_flight_test mavis_cli)
# Real photographs (../shared/data/fox): skips when ../shared is absent.
mavis_test(fox_test SOURCES fox_test.cc DEPS mavis_core LABELS slow TIMEOUT 900)
add_dependencies(fox_test mavis_cli)
# The fox batch three times (twice at 2 threads, once at 1): identical outputs.
mavis_test(repeat_test SOURCES repeat_test.cc DEPS mavis_core LABELS slow TIMEOUT 900)
add_dependencies(repeat_test mavis_cli)
