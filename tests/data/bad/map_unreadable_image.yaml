# bad input: the image is a text file (terrain t_map_garbage.yaml, map t_mapserver_garbage.yaml)
terrains: [t_map_garbage.yaml]
vehicles: [uwv]
output: out
