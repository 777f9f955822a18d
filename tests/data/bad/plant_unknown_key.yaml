# bad input (issue 37): the plant section, plant_unknown_key
terrains: [a]
vehicles: [uwv]
planners: [dsp]
output: out
plant:
  wind: {speed: 1}
