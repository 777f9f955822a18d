# bad input (issue 37): the plant section, plant_unknown_parameter
terrains: [a]
vehicles: [asv]
planners: [dsp]
output: out
plant:
  mismatch: {m99: 1.2}
