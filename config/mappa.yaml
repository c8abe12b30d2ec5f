%YAML:1.0
# The seed's lab map: 5 rows x 10 columns, 15 cones, unknown to the robot
# (TerzoPunto: 1, it scans with the sonar), drawn with OpenCV (DrawMap: 1).
Dimensione:
   altezza: 5
   lunghezza: 10
Inizio:
   x: 5
   y: 2
Arrivo:
   x: 8
   y: 2
Ostacoli:
   numero_ostacoli: 15
   x: [0, 2, 3, 3, 3, 2, 1, 5, 6, 5, 5, 8, 7, 7, 8]
   y: [0, 1, 1, 2, 3, 3, 3, 0, 0, 3, 4, 1, 2, 3, 3]
DrawMap: 1
TerzoPunto: 1
