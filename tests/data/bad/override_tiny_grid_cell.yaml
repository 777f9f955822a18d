# bad input: a grid cell so small that the grid size overflows
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {geometry.grid_cell: 5.0e-324}
