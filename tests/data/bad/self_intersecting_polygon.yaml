# bad input: a self-intersecting (pentagram) obstacle polygon
terrains: [t_self_intersecting.yaml]
vehicles: [uwv]
output: out
