# bad input: a terrain file that does not exist
terrains: [no_such_terrain.yaml]
vehicles: [uwv]
output: out
