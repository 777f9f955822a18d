# bad input: the tolerance inside the velocity bounds below the feasibility tolerance (a feasible plan could break a bound)
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {problem.bound_tolerance: 1.0e-7}
