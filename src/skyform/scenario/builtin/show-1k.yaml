# A built-in show of 1,000 drones: skyform run show-1k --out S (see README, "Shows").
name: show-1k
description: 1,000 drones - a wall of light, a globe that flies past four buildings, a carpet
fleet: 1000
homes: {grid: {spacing: 3, origin: [0, 0]}}        # 32 x 32 on the ground, 3 m apart
standby_altitude: 5
scenes:
  - name: wall
    formation: {shape: grid, center: [0, 60, 50], rows: 25, columns: 40, spacing: 3, plane: xz}
    hold_s: 5
    color: "#ff4020"
  - name: globe
    formation: {shape: sphere, center: [0, 60, 75], radius: 42}
    hold_s: 6
    color: "#2080ff"
  - name: fly
    fly_to: [160, 60, 60]                          # past the buildings, as one formation
    color: "#ffa000"
  - name: carpet
    formation: {shape: grid, center: [160, 60, 60], rows: 25, columns: 40, spacing: 3, plane: xy}
    hold_s: 8
    color: "#ffffff"
landing: home
obstacles:                                         # in the way of the globe's lower half
  - {type: cylinder, x: 75, y: 50, radius: 6, height: 25, name: hall}
  - {type: cylinder, x: 95, y: 75, radius: 5, height: 22, name: tower}
  - {type: cone, x: 110, y: 45, radius: 8, height: 24, name: tree}
  - {type: cylinder, x: 125, y: 65, radius: 4, height: 20, name: mast}
