# bad input: a box whose grid would not fit in memory
terrains: [t_huge_box.yaml]
vehicles: [uwv]
output: out
