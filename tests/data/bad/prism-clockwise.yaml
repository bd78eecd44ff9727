drones: [{start: [0, -10, 5], goal: [0, 10, 5]}]
obstacles:
  - {type: prism, vertices: [[-2, -2], [-2, 2], [2, 2], [2, -2]], height: 10}
