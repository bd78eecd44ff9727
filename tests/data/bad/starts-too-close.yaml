drones:
  - {start: [0, 0, 5], goal: [10, 0, 5]}
  - {start: [0, 1.5, 5], goal: [10, 4, 5]}
