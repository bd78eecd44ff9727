drones: [{start: [0, 0, 5], goal: [30, 0, 5]}, {start: [0, 5, 5], goal: [30, 5, 5]}]
takeoff: {homes: [[0, 0], [15, 28]]}
obstacles:
  - {type: prism, vertices: [[10, 20], [14, 20], [14, 24], [10, 24]], height: 20, motion: {path: [[0, 10, 20], [60, 20, 40]]}}
