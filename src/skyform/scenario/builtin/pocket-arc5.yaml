name: pocket-arc5
description: >-
  A deeper concave pocket (ours): five cylinders on an arc of radius 4 m around (15, 0), spanning
  120 degrees and opening toward the start, 7 cm apart. Every local escape ends inside the pocket;
  the sub-goal escape leads the drone out and around it.
drones:
  - {start: [0, 0, 5], goal: [30, 0, 5]}
obstacles:
  - {type: cylinder, x: 17.0, y: -3.4641, radius: 1.0, height: 20}
  - {type: cylinder, x: 18.4641, y: -2.0, radius: 1.0, height: 20}
  - {type: cylinder, x: 19.0, y: 0.0, radius: 1.0, height: 20}
  - {type: cylinder, x: 18.4641, y: 2.0, radius: 1.0, height: 20}
  - {type: cylinder, x: 17.0, y: 3.4641, radius: 1.0, height: 20}
stop: {goal_tolerance: 0.1, max_iterations: 4000}
