# bad input: a list where an override needs a number
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {cno.budget_s: [1, 2]}
