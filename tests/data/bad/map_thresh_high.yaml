# bad input: occupied_thresh 1.5, outside [0, 1] (terrain t_map_thresh_high.yaml, map t_mapserver_thresh_high.yaml)
terrains: [t_map_thresh_high.yaml]
vehicles: [uwv]
output: out
