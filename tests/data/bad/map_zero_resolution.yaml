# bad input: resolution 0 (terrain t_map_zero_resolution.yaml, map t_mapserver_zero_resolution.yaml)
terrains: [t_map_zero_resolution.yaml]
vehicles: [uwv]
output: out
