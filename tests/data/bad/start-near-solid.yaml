drones:
  - {start: [0, 0, 5], goal: [10, 0, 5]}
  - {start: [0, 4, 5], goal: [10, 4, 5]}
obstacles:
  - {type: cylinder, x: 0, y: 5.1, radius: 1, height: 10}
