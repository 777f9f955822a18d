# bad input: a grid of 3e8 cells (grid cell 0.2 mm, max_grid_cells raised)
terrains: [quick]
vehicles: [uwv]
planners: [ndp]
output: out
overrides: {geometry.grid_cell: 0.0002, geometry.max_grid_cells: 1000000000}
