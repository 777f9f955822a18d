# bad input (issue 37): the plant section, plant_zero_factor
terrains: [a]
vehicles: [uwv]
planners: [dsp]
output: out
plant:
  mismatch: {m_c: 0}
