description: >-
  One drone whose goal lies 1 m from a cylinder, inside rho_obs: the traditional repulsion holds
  it short of the goal; the improved, goal-scaled repulsion lets it arrive.
name: goal-near-obstacle
drones:
  - {start: [0, 0, 5], goal: [10, 0, 5]}
obstacles:
  - {type: cylinder, x: 12.5, y: 0, radius: 1.5, height: 15}
stop: {goal_tolerance: 0.1, max_iterations: 3000}
