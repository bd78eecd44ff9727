drones: [{start: [0, 0, 5], goal: [30, 0, 5]}, {start: [0, 5, 5], goal: [30, 5, 5]}]
obstacles:
  - {type: cylinder, x: 15, y: 20, radius: 1, height: 20, active: [40, 20]}
