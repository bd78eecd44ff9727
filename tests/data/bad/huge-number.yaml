drones:
  - {start: [1.0e+300, 0, 1], goal: [10, 0, 5]}
