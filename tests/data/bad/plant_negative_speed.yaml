# bad input (issue 37): the plant section, plant_negative_speed
terrains: [a]
vehicles: [asv]
planners: [dsp]
output: out
plant:
  current: {speed: -0.1}
