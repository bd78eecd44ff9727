leader: {start: [0, 0, 10], goal: [40, 0, 10]}
followers:
  - {l: 4, alpha_deg: 30}
  - {l: 4, alpha_deg: -30}
drones:
  - {start: [0, 0, 1], goal: [10, 0, 5]}
  - {start: [0, 4, 1], goal: [10, 4, 5]}
