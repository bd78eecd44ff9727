leader: {start: [0, 0, 10], goal: [40, 0, 10]}
followers:
  - {l: 4, beta_deg: 120}
