# The paper's experiment (SPEC §8): terrains (a)-(e) x {UWV, ASV} x both starts x {NDP, DSP}.
# `make reproduce` runs it on all cores and redraws Figs. 1-10 and Table I from the run folders.
experiment: paper
terrains: [a, b, c, d, e]
vehicles: [uwv, asv]
planners: [ndp, dsp]
starts: [0, 1]
seeds: [0]
output: ../results
