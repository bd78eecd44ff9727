drones:
  - {start: [0, 0, 1], goal: [10, 0, 5]}
obstacles:
  - type: cylinder
    x: 5
    y: 20
    radius: 2
    height: 10
    radius: 30
