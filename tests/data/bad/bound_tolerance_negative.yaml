# bad input: a negative tolerance inside the velocity bounds (it would relax them)
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {problem.bound_tolerance: -1.0e-3}
