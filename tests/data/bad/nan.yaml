drones:
  - {start: [.nan, 0, 1], goal: [10, 0, 5]}
