# A boat sails across the show area between two scenes: its mast (a cylinder 2 m in radius,
# 20 m high) crosses the line x = 0 from south to north at 2.5 m/s. The drones form a grid west
# of it, then fly east across its course at 12 m to a grid east of it: the transition waits
# until the boat has passed (the show is timed against the boat where it is at each instant).
# Then a helicopter corridor over x = 0 is closed to drones from t = 30 s to 40 s: the flight
# home waits until it opens again.
#   skyform run examples/show-boat.yaml --out B && skyform check B
name: show-boat
description: 16 drones, a grid west of a boat's course, then east of it once it has passed
fleet: 16
homes: {grid: {spacing: 3, origin: [-40, 0]}}
standby_altitude: 5
scenes:
  - name: west
    formation: {shape: grid, center: [-20, 0, 12], spacing: 3, plane: xy}
    hold_s: 3
    color: "#ff3030"
  - name: east
    formation: {shape: grid, center: [20, 0, 12], spacing: 3, plane: xy}
    hold_s: 5
    color: "#3080ff"
obstacles:
  - type: cylinder
    name: boat
    radius: 2
    height: 20
    motion: {path: [[0, 0, -40], [32, 0, 40]]}
  - type: prism
    name: corridor
    vertices: [[-4, -30], [4, -30], [4, 30], [-4, 30]]
    height: 60
    active: [30, 40]
