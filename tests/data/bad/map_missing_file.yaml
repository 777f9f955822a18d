# bad input: the map YAML does not exist (terrain t_map_missing_file.yaml, map t_mapserver_nope.yaml)
terrains: [t_map_missing_file.yaml]
vehicles: [uwv]
output: out
