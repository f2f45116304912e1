# The thesis's two-obstacle scenario (Sec. 3.5.2.2, planner scenario two_obstacles_9kmh) as a
# whole mission: from (0, 0, 0 deg) to (50, 50, 90 deg) around obstacles at (20, 1.6) and
# (50, 20), into the bay of the destination borders, at the scenario's 9 km/h (2.5 m/s);
# satellites drop to 3 for 10 s on the way (tightly coupled mode).
#
# Decision (actuator limit): the path ends heading north, 90 deg from the start. The ch.7 heading
# model is type 0 (sum |G_i(0)| = 12.94 deg per command unit), so holding 90 deg needs about 7
# units on every wheel; the default limit 3 (plant.yaml, an assumption) holds 38.8 deg. This
# mission raises the limit to 8 on the plant and the controllers (holds 103.5 deg).
extends: mission
name: mission_two_obstacles_9kmh
description: Thesis Sec. 3.5.2.2 (two obstacles, 9 km/h) planned, followed and fused on the simulated ROMWCV
duration_s: 60.0
node_parameters:
  plant:
    actuator_limit: 8.0
    gnss_schedule_times_s: [0.0, 15.0, 25.0]
    gnss_schedule_counts: [8, 3, 8]
  heading_ctrl:
    actuator_limit: 8.0
  planner:
    scenario: two_obstacles_9kmh
    speed_mps: 0.0                         # the scenario's 2.5 m/s
    keep_borders: true                     # the bay around the goal
    initial_goal: [50.0, 50.0, 90.0]
    obstacles: [20.0, 1.6, 2.0, 1.0, 50.0, 20.0, 2.0, 1.0]
