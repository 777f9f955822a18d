# bad input: an unknown planner
terrains: [quick]
vehicles: [uwv]
planners: [ndp, rrt]
output: out
