# Start and goal in the same cell: nothing to do.
size: {rows: 3, cols: 3}
start: [1, 1]
goal: [1, 1]
unknown_map: true
