# Scenario 3, in the English schema: the seed's cones, unknown to the robot.
size: {rows: 5, cols: 10}
start: {x: 5, y: 2}
goal: {x: 8, y: 2}
obstacles: [[0, 0], [2, 1], [3, 1], [3, 2], [3, 3], [2, 3], [1, 3], [5, 0], [6, 0],
            [5, 3], [5, 4], [8, 1], [7, 2], [7, 3], [8, 3]]
draw_map: false
unknown_map: true
