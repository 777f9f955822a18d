# NDP on every terrain, vehicle and start (issue: the NDP must reach the goal in all 20 cases).
experiment: ndp
terrains: [a, b, c, d, e]
vehicles: [uwv, asv]
planners: [ndp]
starts: [0, 1]
seeds: [0]
output: ../results
