# Localisation tests (flight/localization: ESKF, scan-to-map residuals, the filter on a simulated flight).
file(GLOB MAVIS_LOCALIZATION_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/localization_*_test.cc)
mavis_test(flight_localization_test SOURCES ${MAVIS_LOCALIZATION_TESTS} DEPS mavis_flight)
