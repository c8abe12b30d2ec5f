# Two robots swap the ends of a corridor that has one passing bay (north of its middle).
size: {rows: 2, cols: 7}
grid: |
  ###.###
  .......
robots:
  - {name: ada, start: [0, 0], goal: [6, 0], heading: E}
  - {name: bob, start: [6, 0], goal: [0, 0], heading: W}
