# bad input: a box beyond the map extent (terrain t_map_box_beyond.yaml, map t_mapserver_room.yaml)
terrains: [t_map_box_beyond.yaml]
vehicles: [uwv]
output: out
