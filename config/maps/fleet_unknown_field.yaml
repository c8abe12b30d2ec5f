# Eight robots cross a 12 x 12 field whose cones they do not know: each looks into a
# cell before it drives in, and a cone seen has the coordinator plan them all again.
size: {rows: 12, cols: 12}
unknown_map: true
grid: |
  ...##.......
  #.#.###...#.
  ..#.........
  ..........##
  #.......#.##
  .....#..#...
  .........#..
  ...........#
  #.#.........
  #.........#.
  #...........
  .......#..#.
robots:
  - {name: ada, start: [0, 0], goal: [11, 11]}
  - {name: bob, start: [11, 0], goal: [0, 11]}
  - {name: cy, start: [0, 11], goal: [11, 0]}
  - {name: dee, start: [11, 11], goal: [0, 0]}
  - {name: eve, start: [0, 5], goal: [11, 5]}
  - {name: fay, start: [11, 6], goal: [0, 6]}
  - {name: gus, start: [5, 0], goal: [6, 11]}
  - {name: hal, start: [6, 11], goal: [5, 0]}
