# The two MPC-style planners side by side on the 20 paper cases: the IPOPT planner (stage-wise form,
# the default) and FATROP-MPC, in one run so that their solve times compare (REPRODUCTION.md).
experiment: peers-mpc
terrains: [a, b, c, d, e]
vehicles: [uwv, asv]
planners: [ipopt, fatrop]
starts: [0, 1]
seeds: [0]
output: ../results
