# bad input: a negative input bound
terrains: [quick]
vehicles: [v_negative_tau.yaml]
output: out
