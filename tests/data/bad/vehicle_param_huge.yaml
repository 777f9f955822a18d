# bad input: a vehicle parameter so large that the model coefficients overflow
terrains: [quick]
vehicles: [v_param_huge.yaml]
output: out
