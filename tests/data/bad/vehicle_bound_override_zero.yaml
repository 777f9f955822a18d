# bad input: an override that zeroes an input bound
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {vehicle.bounds.tau_max: [0.0, 0.1]}
