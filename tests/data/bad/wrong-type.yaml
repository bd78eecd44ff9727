drones:
  - {start: [0, 0, 1], goal: [10, 0, 5]}
  - {start: [0, 4, 1], goal: [10, 4, 5]}
obstacles:
  - {type: cylinder, x: 5, y: 20, radius: big, height: 10}
