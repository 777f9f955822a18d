# bad input: a zero input bound
terrains: [quick]
vehicles: [v_zero_tau.yaml]
output: out
