# bad input: no resolution key (terrain t_map_no_resolution.yaml, map t_mapserver_no_resolution.yaml)
terrains: [t_map_no_resolution.yaml]
vehicles: [uwv]
output: out
