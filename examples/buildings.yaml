description: >-
  A formation of seven drones flies down a street between two buildings (vertical prisms over
  convex footprints) and past a round tower (a cylinder) to a goal 90 m away.
name: buildings
method: improved
leader:
  start: [0, 0, 12]
  goal: [90, 0, 12]
followers:          # slots behind their leader: distance l [m], horizontal / vertical angle [deg]
  - {l: 4.0, alpha_deg: 30}
  - {l: 4.0, alpha_deg: -30}
  - {l: 8.0, alpha_deg: 30}
  - {l: 6.928203}
  - {l: 8.0, alpha_deg: -30}
  - {l: 4.0, beta_deg: 90}
obstacles:
  # a block of offices north of the street (a quadrilateral footprint, counter-clockwise)
  - {type: prism, vertices: [[25, 6], [42, 5], [44, 18], [27, 20]], height: 30, name: offices}
  # a hexagonal tower south of it
  - type: prism
    vertices: [[50, -16], [58, -16], [62, -11], [58, -6], [50, -6], [46, -11]]
    height: 40
    name: tower
  - {type: cylinder, x: 72, y: 3, radius: 3, height: 25, name: water-tower}
stop: {goal_tolerance: 0.1, max_iterations: 5000}
