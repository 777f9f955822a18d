# bad input: an override of a section that does not exist
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {solver.particles: 10}
