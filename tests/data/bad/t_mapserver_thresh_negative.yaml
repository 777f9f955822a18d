# map_server YAML for the bad-input corpus (thresh_negative)
image: map_room.pgm
mode: trinary
resolution: 0.05
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: -0.1
