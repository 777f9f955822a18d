# bad input: a start in an occupied cell (the pillar) (terrain t_map_start_occupied.yaml, map t_mapserver_room.yaml)
terrains: [t_map_start_occupied.yaml]
vehicles: [uwv]
output: out
