# bad input: box coordinates so large that the box width overflows
terrains: [t_huge_coordinates.yaml]
vehicles: [uwv]
output: out
