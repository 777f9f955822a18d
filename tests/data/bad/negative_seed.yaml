# bad input: a negative seed
terrains: [quick]
vehicles: [uwv]
seeds: [0, -3]
output: out
