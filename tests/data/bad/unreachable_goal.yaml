# bad input: the goal is walled off
terrains: [t_walled_off.yaml]
vehicles: [uwv]
output: out
