# bad input: a seed that is not an integer
terrains: [quick]
vehicles: [uwv]
seeds: [zero]
output: out
