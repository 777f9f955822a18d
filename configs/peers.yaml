# Issue 36 item 5: the four built-in planners side by side on the 20 paper cases (SPEC §8):
# terrains (a)-(e) x {UWV, ASV} x both starts x {NDP, IPOPT, FATROP, DSP}, the settings of
# configs/defaults.yaml. FATROP-MPC (SPEC §4.5 rev. 3) is Procedure 1 with CasADi's FATROP on
# the stage-wise form of problems (4)/(5); IPOPT's planner is the same Procedure on the
# single-shooting form. NDP's and DSP's cases are those of configs/paper.yaml (the same run ids).
#   neuroplan run configs/peers.yaml -j 2 && neuroplan verify results/peers
experiment: peers
terrains: [a, b, c, d, e]
vehicles: [uwv, asv]
planners: [ndp, ipopt, fatrop, dsp]
starts: [0, 1]
seeds: [0]
output: ../results
