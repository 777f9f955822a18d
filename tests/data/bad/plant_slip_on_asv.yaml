# bad input (issue 37): the plant section, plant_slip_on_asv
terrains: [a]
vehicles: [asv]
planners: [dsp]
output: out
plant:
  slip: {ratio: 0.1}
