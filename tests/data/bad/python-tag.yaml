name: !!python/object/apply:os.system ['echo pwned']
drones:
  - {start: [0, 0, 1], goal: [10, 0, 5]}
  - {start: [0, 4, 1], goal: [10, 4, 5]}
