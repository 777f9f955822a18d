# bad input: an unknown terrain name
terrains: [zz]
vehicles: [uwv]
output: out
