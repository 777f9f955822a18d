# bad input: not UTF-8 (Latin-1 bytes)
experiment: café
terrains: [quick]
vehicles: [uwv]
output: out
