# Four robots cross the seed's arena through its middle: two along row 2, two along
# column 4 (the seed's cones, known).
size: {rows: 5, cols: 10}
grid: |
  .....#....
  .###.#.##.
  ...#...#..
  ..##....#.
  #....##...
robots:
  - {name: ada, start: [0, 2], goal: [9, 2], heading: E}
  - {name: bob, start: [9, 2], goal: [0, 2], heading: W}
  - {name: cy, start: [4, 4], goal: [4, 0], heading: S}
  - {name: dee, start: [4, 0], goal: [4, 4], heading: N}
