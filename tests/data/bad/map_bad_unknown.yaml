# bad input: unknown: maybe (terrain t_map_bad_unknown.yaml, map t_mapserver_room.yaml)
terrains: [t_map_bad_unknown.yaml]
vehicles: [uwv]
output: out
