# bad input: an unknown vehicle name
terrains: [quick]
vehicles: [tank]
output: out
