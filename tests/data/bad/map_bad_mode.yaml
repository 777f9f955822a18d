# bad input: mode binary (trinary | scale | raw) (terrain t_map_bad_mode.yaml, map t_mapserver_bad_mode.yaml)
terrains: [t_map_bad_mode.yaml]
vehicles: [uwv]
output: out
