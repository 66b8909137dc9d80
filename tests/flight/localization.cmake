# Localisation tests (flight/localization: ESKF, scan-to-map residuals, the filter on a simulated flight, the
# online estimator and its faults).
mavis_test(flight_localization_test SOURCES localization_eskf_test.cc localization_filter_test.cc localization_online_test.cc
           DEPS mavis_flight)
# VGICP (flight/localization/vgicp.h): Jacobian, recovery of known transforms, serial == parallel, bad options.
mavis_test(flight_vgicp_test SOURCES localization_vgicp_test.cc DEPS mavis_flight)
# Global relocalisation (flight/localization/relocalize.h): kidnapped poses in `small`, rejected scans, bad options.
mavis_test(flight_relocalize_test SOURCES localization_relocalize_test.cc DEPS mavis_flight)
# `mavis relocalize` (runs the built binary): a kidnapped scan found in a map file, bad input refused.
mavis_test(flight_relocalize_cli_test SOURCES relocalize_cli_test.cc DEPS mavis_flight)
add_dependencies(flight_relocalize_cli_test mavis_cli)
