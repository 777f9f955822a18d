# bad input: NaN in an input bound
terrains: [quick]
vehicles: [v_nan_bound.yaml]
output: out
