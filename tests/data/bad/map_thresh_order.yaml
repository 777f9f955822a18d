# bad input: free_thresh above occupied_thresh (terrain t_map_thresh_order.yaml, map t_mapserver_thresh_order.yaml)
terrains: [t_map_thresh_order.yaml]
vehicles: [uwv]
output: out
