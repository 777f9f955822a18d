# map_server YAML for the bad-input corpus (negate_two)
image: map_room.pgm
mode: trinary
resolution: 0.05
origin: [0.0, 0.0, 0.0]
negate: 2
occupied_thresh: 0.65
free_thresh: 0.196
