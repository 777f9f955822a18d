# Issue 37 item 5: the base experiment of the robustness sweeps (configs/robustness/*.yaml,
# `make robustness`): terrains (a)-(e), start 0, NDP, the IPOPT planner and DSP. Tp is 120 s
# for both vehicles (twice the slowest nominal arrival on these terrains, 58.5 s; SPEC's 300 s
# for the ASV would only let the runs that stall under a disturbance run longer), so a run
# that arrives within it arrives as in the paper's setting.
experiment: robustness
terrains: [a, b, c, d, e]
vehicles: [uwv, asv]
planners: [ndp, ipopt, dsp]
starts: [0]
seeds: [0]
output: ../results/robustness
overrides:
  horizon.Tp: 120.0
