# bad input: a zero-area obstacle polygon
terrains: [t_degenerate_polygon.yaml]
vehicles: [uwv]
output: out
