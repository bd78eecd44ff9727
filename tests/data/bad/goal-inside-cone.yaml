leader: {start: [0, 0, 10], goal: [40, 0, 10]}
followers:
  - {l: 4, alpha_deg: 30}
  - {l: 4, alpha_deg: -30}
obstacles:
  - {type: cone, x: 36.5, y: -2, radius: 2, height: 20}
