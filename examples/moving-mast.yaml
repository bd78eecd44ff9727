# A ship passes the harbour during the show: its mast (a cylinder 1.5 m in radius, 25 m high)
# crosses the drones' path. The drones fly west to east at 10 m; the ship sails north at 1 m/s
# and stands among their lanes (y from -7.5 to 7.5) from about t = 8 s to 28 s: whenever they
# cross x = 0 in that time, it is there.
name: moving-mast
description: a ship's mast crosses six drones' path while they fly across the harbour
drones:
  - {start: [-30, -7.5, 10], goal: [30, -7.5, 10]}
  - {start: [-30, -4.5, 10], goal: [30, -4.5, 10]}
  - {start: [-30, -1.5, 10], goal: [30, -1.5, 10]}
  - {start: [-30, 1.5, 10], goal: [30, 1.5, 10]}
  - {start: [-30, 4.5, 10], goal: [30, 4.5, 10]}
  - {start: [-30, 7.5, 10], goal: [30, 7.5, 10]}
obstacles:
  - type: cylinder
    name: mast
    radius: 1.5
    height: 25
    motion: {path: [[0, 0, -18], [40, 0, 22]]}
