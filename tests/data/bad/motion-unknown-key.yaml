drones: [{start: [0, 0, 5], goal: [30, 0, 5]}, {start: [0, 5, 5], goal: [30, 5, 5]}]
obstacles:
  - {type: cone, radius: 1, height: 20, motion: {route: [[0, 15, -20]]}}
