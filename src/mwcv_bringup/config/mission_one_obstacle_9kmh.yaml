# The thesis's one-obstacle scenario (Sec. 3.5.2.1, planner scenario one_obstacle_9kmh) as a
# whole mission: (0, 0, 0 deg) -> (50, 50, 90 deg) around an obstacle at (20, 1.6), at 2.5 m/s.
# Actuator limit 8: see mission_two_obstacles_9kmh.yaml (90 deg of heading on the type-0 model).
extends: mission_two_obstacles_9kmh
name: mission_one_obstacle_9kmh
description: Thesis Sec. 3.5.2.1 (one obstacle, 9 km/h) planned, followed and fused on the simulated ROMWCV
node_parameters:
  planner:
    scenario: one_obstacle_9kmh
    obstacles: [20.0, 1.6, 2.0, 1.0]
