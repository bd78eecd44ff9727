limits: {min_distance: 2, min_vertical_distance: 1.5}
drones:
  - {start: [0, 0, 5], goal: [10, 0, 5]}
  - {start: [0, 6, 5], goal: [10, 6, 5]}
