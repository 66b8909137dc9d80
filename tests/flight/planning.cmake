# Planning and control tests (flight/planning, flight/control).
file(GLOB MAVIS_PLANNING_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/planning_*_test.cc)
mavis_test(flight_planning_test SOURCES ${MAVIS_PLANNING_TESTS} DEPS mavis_flight)
file(GLOB MAVIS_CONTROL_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/control_*_test.cc)
mavis_test(flight_control_test SOURCES ${MAVIS_CONTROL_TESTS} DEPS mavis_flight)
