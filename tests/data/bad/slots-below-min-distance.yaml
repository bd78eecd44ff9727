limits: {min_distance: 4}
leader: {start: [0, 0, 10], goal: [40, 0, 10]}
followers:
  - {l: 3.5, alpha_deg: 0}
