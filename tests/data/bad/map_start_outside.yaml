# bad input: a start outside the map (the box is its extent) (terrain t_map_start_outside.yaml, map t_mapserver_room.yaml)
terrains: [t_map_start_outside.yaml]
vehicles: [uwv]
output: out
