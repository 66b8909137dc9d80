# Mission tests (flight/mission: the `fly` closed loop on the small site).
mavis_test(flight_mission_test SOURCES mission_fly_test.cc mission_scene.cc DEPS mavis_flight TIMEOUT 300)
# The same site flown on the ESKF estimate: the issue's bars, a LiDAR dropout stopping the mission safely,
# a landing on the same fault, worst-case IMU biases (four flights of one column: ~55 s, more on a loaded machine).
mavis_test(flight_mission_estimate_test SOURCES mission_estimate_test.cc mission_scene.cc DEPS mavis_flight
           LABELS slow TIMEOUT 600)
