# bad input: a hand-made free-space cell outside the box
terrains: [t_free_space_outside.yaml]
vehicles: [uwv]
output: out
