# bad input: an override key that does not exist
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {geometry.grid_size: 0.1}
