# Ada's goal is in the middle of the corridor Bob must cross: she waits in the bay
# (north of the corridor) while he passes, then takes her cell.
size: {rows: 2, cols: 7}
grid: |
  ##.####
  .......
robots:
  - {name: ada, start: [6, 0], goal: [3, 0], heading: W}
  - {name: bob, start: [0, 0], goal: [6, 0], heading: E}
