# Ada's goal lies beyond a wall whose one gap holds a cone, taken away at t = 40 s of
# the arena's clock. Ada, cones unknown, finds the wall and is shut in: she waits, the
# cones she saw age (as for a robot alone shut in), she is sent to look again, and once
# the gap is open she goes through. Bob is not held up.
size: {rows: 3, cols: 6}
unknown_map: true
forget_after_moves: 6
grid: |
  ...#..
  ...#..
  ...#..
events:
  - {t: 40, remove: [3, 0]}
robots:
  - {name: ada, start: [0, 1], goal: [5, 1], heading: E}
  - {name: bob, start: [0, 0], goal: [2, 2], heading: E}
