# Known obstacles that wall the goal in: the robot must say so and not move.
size: {rows: 5, cols: 10}
start: {x: 0, y: 0}
goal: {x: 8, y: 3}
obstacles: [[7, 2], [8, 2], [9, 2], [7, 3], [7, 4], [9, 3], [9, 4], [8, 4]]
unknown_map: false
