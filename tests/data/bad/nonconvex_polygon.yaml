# bad input: a non-convex obstacle polygon
terrains: [t_nonconvex_polygon.yaml]
vehicles: [uwv]
output: out
