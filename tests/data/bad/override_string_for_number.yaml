# bad input: a string where an override needs a number
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {horizon.T: "two seconds"}
