# A short known-map mission (4 moves round one cone), for a first run on a
# real arena or on the virtual brick: gridnav run config/maps/short.yaml --backend virtual-nxt
size: {rows: 2, cols: 4}
start: [0, 0]
goal: [3, 1]
obstacles: [[2, 0]]
