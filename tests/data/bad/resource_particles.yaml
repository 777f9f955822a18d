# bad input: a hundred million particles: valid, but no machine holds the population
terrains: [quick]
vehicles: [uwv]
planners: [ndp]
output: out
overrides: {cno.particles: 100000000}
