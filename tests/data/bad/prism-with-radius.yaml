drones: [{start: [0, -10, 5], goal: [0, 10, 5]}]
obstacles:
  - {type: prism, x: 0, y: 0, radius: 2, height: 10}
