description: >-
  A Type 2 local minimum: two cylinders either side of the straight path, 1 m apart, whose repulsions add
  up to cancel the attraction in front of the gap. The weighted repulsion lets the drone through.
name: trap-type2
drones:
  - {start: [0, 0, 5], goal: [25, 0, 5]}
obstacles:
  - {type: cylinder, x: 15, y: 3.5, radius: 3, height: 20}
  - {type: cylinder, x: 15, y: -3.5, radius: 3, height: 20}
stop: {goal_tolerance: 0.1, max_iterations: 3000}
