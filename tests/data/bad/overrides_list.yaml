# bad input: overrides as a list, not a mapping
terrains: [quick]
vehicles: [uwv]
output: out
overrides: [cno.particles, 10]
