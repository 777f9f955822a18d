# bad input: a start inside an inflated obstacle
terrains: [t_start_in_obstacle.yaml]
vehicles: [uwv]
output: out
