# bad input: a map with a rotated origin (yaw 0.5 rad) (terrain t_map_yaw.yaml, map t_mapserver_yaw.yaml)
terrains: [t_map_yaw.yaml]
vehicles: [uwv]
output: out
