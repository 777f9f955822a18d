# A reduced paper experiment for CI (`make reproduce-ci`): terrains (a) and (d), both
# vehicles, start 0, NDP and DSP. Same defaults as configs/paper.yaml.
experiment: paper-ci
terrains: [a, d]
vehicles: [uwv, asv]
planners: [ndp, dsp]
starts: [0]
seeds: [0]
output: ../results
