# bad input: sub-step h = 0 in the vehicle file
terrains: [quick]
vehicles: [v_h_zero.yaml]
output: out
