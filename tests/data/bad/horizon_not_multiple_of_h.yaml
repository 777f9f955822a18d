# bad input: T is not a whole number of sub-steps h
terrains: [quick]
vehicles: [v_t_not_multiple.yaml]
output: out
