# bad input: a value outside the choices of a string setting
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {neuro.metric: newtonian}
