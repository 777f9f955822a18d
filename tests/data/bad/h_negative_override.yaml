# bad input: sub-step h < 0 as an override
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {horizon.h: -0.1}
