# bad input: a negative count
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {ipopt.multistart: -1}
