# bad input: a start index beyond the terrain starts
terrains: [quick]
vehicles: [uwv]
starts: [0, 5]
output: out
