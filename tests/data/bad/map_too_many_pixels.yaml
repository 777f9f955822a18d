# bad input: an image header claiming 10^10 pixels (resource limit) (terrain t_map_huge.yaml, map t_mapserver_huge.yaml)
terrains: [t_map_huge.yaml]
vehicles: [uwv]
output: out
