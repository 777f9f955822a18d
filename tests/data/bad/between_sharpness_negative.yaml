# bad input: a negative sharpness of the smooth max joining the rows between the nodes (it would be a smooth min: the samples' bounds would not hold)
terrains: [quick]
vehicles: [asv]
output: out
overrides: {problem.between_sharpness: -10.0}
