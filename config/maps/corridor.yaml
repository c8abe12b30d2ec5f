# A cone is put on the corridor ahead while the robot drives (t = 7 s,
# simulated): the robot must notice it and go round.
size: {rows: 3, cols: 10}
start: [0, 1]
goal: [9, 1]
unknown_map: true
events:
  - {t: 7.0, add: [5, 1]}
