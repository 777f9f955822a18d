# bad input: a start outside the box
terrains: [t_start_outside_box.yaml]
vehicles: [uwv]
output: out
