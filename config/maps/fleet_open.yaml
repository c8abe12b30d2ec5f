# Three robots cross an open 4 x 6 field: ways round each other everywhere.
size: {rows: 4, cols: 6}
obstacles: [[2, 2]]
robots:
  - {name: ada, start: [0, 0], goal: [5, 3], heading: E}
  - {name: bob, start: [5, 0], goal: [0, 3], heading: W}
  - {name: cy, start: [0, 3], goal: [5, 0], heading: E}
