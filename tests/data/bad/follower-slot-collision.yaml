leader: {start: [0, 0, 10], goal: [40, 0, 10]}
followers:
  - {l: 4, alpha_deg: 30}
  - {l: 4, alpha_deg: 30, start: [-10, 0, 10]}
