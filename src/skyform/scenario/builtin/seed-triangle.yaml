description: >-
  The paper's demonstration: a leader and five followers in a triangle fly past a cylinder and
  a cone to a goal 80 m away.
name: seed-triangle
method: improved
leader:
  start: [0, 0, 10]
  goal: [80, 0, 10]
followers:          # slots behind the formation leader: distance l [m], horizontal / vertical angle [deg]
  - {l: 4.0, alpha_deg: 30, beta_deg: 0}
  - {l: 4.0, alpha_deg: -30, beta_deg: 0}
  - {l: 8.0, alpha_deg: 30, beta_deg: 0}
  - {l: 6.928203, alpha_deg: 0, beta_deg: 0}
  - {l: 8.0, alpha_deg: -30, beta_deg: 0}
obstacles:
  - {type: cylinder, x: 25, y: 5, radius: 3, height: 20}
  - {type: cone, x: 50, y: -6, radius: 6, height: 25}
stop: {goal_tolerance: 0.1, max_iterations: 5000}
