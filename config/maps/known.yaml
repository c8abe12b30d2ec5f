%YAML:1.0
# Scenario 2: the seed's cones, known in advance: plan, then follow.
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
DrawMap: 0
TerzoPunto: 0
