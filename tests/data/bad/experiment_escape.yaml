# bad input: an experiment name that escapes the output root
experiment: ../escape
terrains: [quick]
vehicles: [uwv]
output: out
