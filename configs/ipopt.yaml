# The IPOPT reference planner (SPEC §4.5) on the paper's grid: same problems, same Procedure 1.
experiment: ipopt
terrains: [a, b, c, d, e]
vehicles: [uwv, asv]
planners: [ipopt]
starts: [0, 1]
seeds: [0]
output: ../results
