description: >-
  A Type 1 local minimum: drone, cylinder and goal in one line, so the cylinder's repulsion
  exactly balances the attraction in front of it. The escape force turns the drone around it.
name: trap-type1
drones:
  - {start: [0, 0, 5], goal: [30, 0, 5]}
obstacles:
  - {type: cylinder, x: 15, y: 0, radius: 2, height: 20}
stop: {goal_tolerance: 0.1, max_iterations: 3000}
