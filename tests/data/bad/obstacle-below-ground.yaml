# an obstacle sunk 5 m into the ground: obstacles stand on z = 0, there is no base z
drones:
  - {start: [0, 0, 1], goal: [10, 0, 5]}
  - {start: [0, 4, 1], goal: [10, 4, 5]}
obstacles:
  - {type: cylinder, x: 5, y: 20, z: -5, radius: 2, height: 10}
