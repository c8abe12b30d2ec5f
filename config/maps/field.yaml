# A field of cones, 10 rows x 14 columns, 22% of the cells, unknown to the
# robot. The picture's first line is the north row (y = 9).
size: {rows: 10, cols: 14}
start: [0, 0]
goal: [13, 9]
unknown_map: true
grid: |
  .#...##....#..
  #..#.#..##....
  #.#....#.#.#..
  ...##.........
  .###....#.....
  ..###..#.##..#
  .....##...##..
  .#..#..#.#.###
  #......#......
  ...##.##......
