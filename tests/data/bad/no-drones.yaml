drones: []
