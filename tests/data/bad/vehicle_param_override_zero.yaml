# bad input: an override that makes the vehicle invalid (wheel radius 0)
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {vehicle.params.r: 0.0}
