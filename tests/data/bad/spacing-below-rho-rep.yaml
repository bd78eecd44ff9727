params: {rho_rep: 3}
leader: {start: [0, 0, 10], goal: [40, 0, 10]}
followers:
  - {l: 2.5}
