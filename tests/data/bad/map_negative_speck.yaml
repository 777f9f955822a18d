# bad input: speck_area -1 (terrain t_map_negative_speck.yaml, map t_mapserver_room.yaml)
terrains: [t_map_negative_speck.yaml]
vehicles: [uwv]
output: out
