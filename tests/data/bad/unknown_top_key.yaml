# bad input: a misspelt top-level key
terrains: [quick]
vehicles: [uwv]
planner: [ndp]
output: out
