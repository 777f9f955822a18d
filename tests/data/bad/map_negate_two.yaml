# bad input: negate 2 (terrain t_map_negate_two.yaml, map t_mapserver_negate_two.yaml)
terrains: [t_map_negate_two.yaml]
vehicles: [uwv]
output: out
