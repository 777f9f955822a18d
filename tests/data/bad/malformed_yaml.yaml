# bad input: unclosed flow sequence
experiment: malformed
terrains: [quick
vehicles: [uwv]
output: out
