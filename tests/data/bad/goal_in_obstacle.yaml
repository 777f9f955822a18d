# bad input: a goal inside an obstacle
terrains: [t_goal_in_obstacle.yaml]
vehicles: [uwv]
output: out
