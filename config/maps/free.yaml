%YAML:1.0
# Scenario 1: no obstacles.
Dimensione:
   altezza: 5
   lunghezza: 10
Inizio:
   x: 0
   y: 0
Arrivo:
   x: 9
   y: 4
Ostacoli:
   numero_ostacoli: 0
   x: []
   y: []
DrawMap: 0
TerzoPunto: 0
