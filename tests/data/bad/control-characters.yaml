drones: [{start: [0, 0, 1], goal: [5, 0, 1]}]
# a key holding a newline and a terminal escape (clear screen): quoted in the message
"evil\nkey\u001b[2J": 1
