# bad input: terrain obstacles as a mapping, not a list
terrains: [t_obstacles_mapping.yaml]
vehicles: [uwv]
output: out
