# Planning and control tests (flight/planning, flight/control).
mavis_test(flight_planning_test
  SOURCES planning_bspline_test.cc planning_exploration_test.cc planning_plan_stage_test.cc planning_route_test.cc
          planning_scan_path_test.cc planning_voxel_map_test.cc
  DEPS mavis_flight)
mavis_test(flight_control_test SOURCES control_tracker_test.cc DEPS mavis_flight)
