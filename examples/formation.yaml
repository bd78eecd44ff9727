# A skyform scenario: a leader and three followers fly past a cylinder and a cone.
# Lengths in metres, angles in degrees. Run it with:  skyform run examples/formation.yaml
name: example-formation
description: A leader and three followers in a V fly past a cylinder and a cone.
method: improved            # or: traditional (the paper's unmodified APF)

params:                     # the paper's table; every key is optional
  k_att: 1.0                # attraction gain K_att
  k_obs: 10.0               # obstacle repulsion gain K_obs
  k_rep: 10.0               # inter-drone repulsion gain K_rep
  rho_obs: 3.0              # obstacle influence distance [m]
  rho_rep: 3.0              # inter-drone influence distance [m]
  step: 0.1                 # distance moved per iteration d [m]
  re: 0.7                   # the paper's tuning coefficient, in (0, 1)
  m: 2                      # attractive exponent

leader:
  start: [0, 0, 10]         # [x, y, z]: X front, Y left, Z up, ground at z = 0
  goal: [60, 0, 12]
  color: "#ff3030"          # optional lights colour, #rrggbb

followers:                  # slots behind their leader: X_g = X_0 - l cos(alpha) cos(beta), ...
  - {l: 4, alpha_deg: 40, beta_deg: 0}
  - {l: 4, alpha_deg: -40, beta_deg: 0}
  - {l: 6, alpha_deg: 0, beta_deg: 20, start: [-6, 0, 8]}   # start defaults to the slot

# Instead of leader/followers, independent drones (each its own leader):
# drones:
#   - {start: [0, 0, 0], goal: [10, 0, 20]}

obstacles:                  # vertical solids standing on the ground
  - {type: cylinder, x: 20, y: 4, radius: 2, height: 30}
  - {type: cone, x: 40, y: -5, radius: 5, height: 25}

stop:
  goal_tolerance: 0.1       # arrival radius [m]
  max_iterations: 5000

limits:                     # used when the plan is timed for flight [m/s, m/s^2]
  max_speed_xy: 8
  max_speed_z: 3
  max_acceleration: 4
