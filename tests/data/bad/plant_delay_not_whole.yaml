# bad input (issue 37): the plant section, plant_delay_not_whole
terrains: [a]
vehicles: [uwv]
planners: [dsp]
output: out
plant:
  delay: 0.25
