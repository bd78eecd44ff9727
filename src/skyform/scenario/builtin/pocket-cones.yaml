name: pocket-cones
description: >-
  A concave pocket of cones (ours): four cones 40 m tall on an arc of radius 3.5 m around
  (15, 0), spanning 100 degrees and opening toward the start; at the drone's height of 5 m their
  sections (radius 1.1 m) overlap into one curved wall. Every local escape ends inside the pocket
  (the cones' slope also lifts the drone); the sub-goal escape leads it out and around.
drones:
  - {start: [0, 0, 5], goal: [30, 0, 5]}
obstacles:
  - {type: cone, x: 17.2498, y: -2.6812, radius: 1.2571, height: 40}
  - {type: cone, x: 18.353, y: -1.0038, radius: 1.2571, height: 40}
  - {type: cone, x: 18.353, y: 1.0038, radius: 1.2571, height: 40}
  - {type: cone, x: 17.2498, y: 2.6812, radius: 1.2571, height: 40}
stop: {goal_tolerance: 0.1, max_iterations: 4000}
