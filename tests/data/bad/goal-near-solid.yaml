drones:
  - {start: [0, 0, 5], goal: [10, 0, 5]}
  - {start: [0, 4, 5], goal: [10, 4, 12.1]}
obstacles:
  - {type: cylinder, x: 10, y: 4, radius: 1, height: 12}
