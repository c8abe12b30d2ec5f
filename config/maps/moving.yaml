# Scenario 3 with moving obstacles, as the seed's figure 6: the robot starts
# shut in a pocket; at t = 120 s (simulated) a cone is taken away and a way
# opens. Blocked cells are forgotten after 6 moves, so the robot re-checks.
size: {rows: 5, cols: 10}
start: {x: 1, y: 1}
goal: {x: 8, y: 3}
obstacles: [[0, 2], [1, 2], [2, 2], [3, 2], [3, 1], [3, 0]]
unknown_map: true
forget_after_moves: 6
events:
  - {t: 120.0, remove: [3, 1]}
  - {t: 200.0, add: [6, 3]}
