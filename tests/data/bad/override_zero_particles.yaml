# bad input: zero particles (a count that must be >= 1)
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {cno.particles: 0}
