name: pocket-arc3
description: >-
  A concave pocket (ours): three cylinders on an arc of radius 3.5 m around (15, 0), spanning
  120 degrees and opening toward the start, 0.3 m apart (less than twice a drone's minimum clearance
  of 0.2 m). Every local escape ends inside the pocket; the sub-goal escape leads the drone out and
  around it (params: {subgoal: false} shows the trap).
drones:
  - {start: [0, 0, 5], goal: [30, 0, 5]}
obstacles:
  - {type: cylinder, x: 16.75, y: -3.0311, radius: 1.6, height: 20}
  - {type: cylinder, x: 18.5, y: 0.0, radius: 1.6, height: 20}
  - {type: cylinder, x: 16.75, y: 3.0311, radius: 1.6, height: 20}
stop: {goal_tolerance: 0.1, max_iterations: 4000}
