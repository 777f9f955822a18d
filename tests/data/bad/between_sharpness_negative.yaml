# bad input: a negative sharpness of the smooth max joining the rows between the nodes (0 means a row per sample; below 0 has no meaning)
terrains: [quick]
vehicles: [asv]
output: out
overrides: {problem.between_sharpness: -10.0}
