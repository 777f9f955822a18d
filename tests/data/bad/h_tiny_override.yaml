# bad input: h so small that T/h overflows
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {horizon.h: 1.0e-308}
