# bad input: a rectangle of (almost) zero area
terrains: [t_thin_rect.yaml]
vehicles: [uwv]
output: out
