# Mission tests (flight/mission: the `fly` closed loop on the small site).
mavis_test(flight_mission_test SOURCES mission_fly_test.cc DEPS mavis_flight TIMEOUT 300)
