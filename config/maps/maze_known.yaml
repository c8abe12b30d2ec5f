# A perfect maze, 7 rows x 11 columns, corridors one cell wide with dead ends;
# known in advance: the robot plans the one way through. The picture's first line is the north row (y = 6).
size: {rows: 7, cols: 11}
start: [0, 0]
goal: [10, 6]
unknown_map: false
grid: |
  .......#...
  ####.#.###.
  ...#.#.....
  .#.#.#####.
  .#...#...#.
  .#####.#.#.
  .#.....#...
