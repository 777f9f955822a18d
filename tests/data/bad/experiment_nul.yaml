# bad input: an experiment name with a NUL character
experiment: "run\0one"
terrains: [quick]
vehicles: [uwv]
output: out
