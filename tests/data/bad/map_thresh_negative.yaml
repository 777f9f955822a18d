# bad input: free_thresh -0.1, outside [0, 1] (terrain t_map_thresh_negative.yaml, map t_mapserver_thresh_negative.yaml)
terrains: [t_map_thresh_negative.yaml]
vehicles: [uwv]
output: out
