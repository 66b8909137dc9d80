# Planning, control and mission: the `fly` mission flies the simulated sensors of capture/.
target_link_libraries(mavis_flight PUBLIC mavis_capture)
