# bad input: the image file does not exist (terrain t_map_no_image.yaml, map t_mapserver_no_image.yaml)
terrains: [t_map_no_image.yaml]
vehicles: [uwv]
output: out
