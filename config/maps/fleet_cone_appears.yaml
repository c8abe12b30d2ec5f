# A cone appears on Ada's row while the fleet drives (at t = 8 s of each robot's
# simulator): she sees it before she drives in, and the coordinator plans the
# fleet again round it.
size: {rows: 3, cols: 8}
unknown_map: true
obstacles: [[2, 2], [5, 0]]
events:
  - {t: 8, add: [5, 1]}
robots:
  - {name: ada, start: [0, 1], goal: [7, 1], heading: E}
  - {name: bob, start: [7, 2], goal: [0, 2], heading: W}
  - {name: cy, start: [0, 0], goal: [7, 0], heading: E}
