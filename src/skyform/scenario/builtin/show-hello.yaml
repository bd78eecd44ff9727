# A first show: 100 drones take off from a grid, form a ring, a ball, fly the ball past two trees
# as one leader-follower formation (the paper's method), spell "HI" and land where they started.
#   skyform run examples/show-hello.yaml --out S && skyform check S
#   skyform export S --format skyc -o S/show.skyc && skyform view S -o S/show.html
name: show-hello
description: 100 drones, ring to sphere to text, past two trees
fleet: 100
homes: {grid: {spacing: 3, origin: [40, -45]}}  # 10 x 10 on the ground, 3 m apart
standby_altitude: 5                           # every drone climbs to 5 m first
scenes:                                       # in order; each formation is reached, then held
  - name: ring
    formation: {shape: ring, center: [0, 0, 50], radius: 40, count: 80}   # 20 spares wait
    hold_s: 5
    color: "#ff3030"
  - name: ball
    formation: {shape: sphere, center: [0, 0, 45], radius: 16}
    hold_s: 5
    color: "#3080ff"
  - name: move
    fly_to: [75, 0, 45]                       # the ball flies past the trees as one formation
  - name: hi
    formation: {shape: text, text: "HI", center: [75, 0, 76], height: 44}
    hold_s: 8
    color: "#ffd040"
landing: home                                 # back to each drone's own home
obstacles:                                    # two trees in the way of the ball's flight
  - {type: cone, x: 35, y: 10, radius: 5, height: 40, name: tree-1}
  - {type: cone, x: 45, y: -12, radius: 5, height: 36, name: tree-2}
