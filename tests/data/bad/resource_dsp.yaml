# bad input: a DSP command grid of 10^5 x 10^5 candidates
terrains: [quick]
vehicles: [uwv]
planners: [dsp]
output: out
overrides: {dsp.n: 100000}
