# Mission tests (flight/mission: the `fly` closed loop on the small site).
file(GLOB MAVIS_MISSION_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/mission_*_test.cc)
mavis_test(flight_mission_test SOURCES ${MAVIS_MISSION_TESTS} DEPS mavis_flight TIMEOUT 300)
