name: grid-to-rings
description: 24 drones from a 6 x 4 grid at 12 m to two rings at 20-22 m, 70 m away,
  goals in reversed order, past a cylinder, a cone and a prism
drones:
- name: d00
  start:
  - 0.0
  - -6.0
  - 12.0
  goal:
  - 85.447
  - -4.169
  - 22.0
- name: d01
  start:
  - 0.0
  - -2.0
  - 12.0
  goal:
  - 81.293
  - -11.334
  - 22.0
- name: d02
  start:
  - 0.0
  - 2.0
  - 12.0
  goal:
  - 74.113
  - -15.462
  - 22.0
- name: d03
  start:
  - 0.0
  - 6.0
  - 12.0
  goal:
  - 65.831
  - -15.447
  - 22.0
- name: d04
  start:
  - 4.0
  - -6.0
  - 12.0
  goal:
  - 58.666
  - -11.293
  - 22.0
- name: d05
  start:
  - 4.0
  - -2.0
  - 12.0
  goal:
  - 54.538
  - -4.113
  - 22.0
- name: d06
  start:
  - 4.0
  - 2.0
  - 12.0
  goal:
  - 54.553
  - 4.169
  - 22.0
- name: d07
  start:
  - 4.0
  - 6.0
  - 12.0
  goal:
  - 58.707
  - 11.334
  - 22.0
- name: d08
  start:
  - 8.0
  - -6.0
  - 12.0
  goal:
  - 65.887
  - 15.462
  - 22.0
- name: d09
  start:
  - 8.0
  - -2.0
  - 12.0
  goal:
  - 74.169
  - 15.447
  - 22.0
- name: d10
  start:
  - 8.0
  - 2.0
  - 12.0
  goal:
  - 81.334
  - 11.293
  - 22.0
- name: d11
  start:
  - 8.0
  - 6.0
  - 12.0
  goal:
  - 85.462
  - 4.113
  - 22.0
- name: d12
  start:
  - 12.0
  - -6.0
  - 12.0
  goal:
  - 78.66
  - -5.0
  - 20.0
- name: d13
  start:
  - 12.0
  - -2.0
  - 12.0
  goal:
  - 75.0
  - -8.66
  - 20.0
- name: d14
  start:
  - 12.0
  - 2.0
  - 12.0
  goal:
  - 70.0
  - -10.0
  - 20.0
- name: d15
  start:
  - 12.0
  - 6.0
  - 12.0
  goal:
  - 65.0
  - -8.66
  - 20.0
- name: d16
  start:
  - 16.0
  - -6.0
  - 12.0
  goal:
  - 61.34
  - -5.0
  - 20.0
- name: d17
  start:
  - 16.0
  - -2.0
  - 12.0
  goal:
  - 60.0
  - 0.0
  - 20.0
- name: d18
  start:
  - 16.0
  - 2.0
  - 12.0
  goal:
  - 61.34
  - 5.0
  - 20.0
- name: d19
  start:
  - 16.0
  - 6.0
  - 12.0
  goal:
  - 65.0
  - 8.66
  - 20.0
- name: d20
  start:
  - 20.0
  - -6.0
  - 12.0
  goal:
  - 70.0
  - 10.0
  - 20.0
- name: d21
  start:
  - 20.0
  - -2.0
  - 12.0
  goal:
  - 75.0
  - 8.66
  - 20.0
- name: d22
  start:
  - 20.0
  - 2.0
  - 12.0
  goal:
  - 78.66
  - 5.0
  - 20.0
- name: d23
  start:
  - 20.0
  - 6.0
  - 12.0
  goal:
  - 80.0
  - 0.0
  - 20.0
obstacles:
- type: cylinder
  x: 35
  y: 4
  radius: 3
  height: 40
- type: cone
  x: 45
  y: -10
  radius: 6
  height: 35
- type: prism
  vertices:
  - - 28
    - -20
  - - 34
    - -20
  - - 34
    - -14
  - - 28
    - -14
  height: 30
stop:
  goal_tolerance: 0.1
  max_iterations: 6000
