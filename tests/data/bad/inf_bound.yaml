# bad input: .inf in a velocity bound
terrains: [quick]
vehicles: [v_inf_bound.yaml]
output: out
