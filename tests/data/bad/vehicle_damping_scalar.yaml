# bad input: an ASV damping coefficient given as a number, not [constant, |.|-coefficient]
terrains: [quick]
vehicles: [v_damping_scalar.yaml]
output: out
