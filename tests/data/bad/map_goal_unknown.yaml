# bad input: the goal in an unknown cell (unknown: occupied) (terrain t_map_goal_unknown.yaml, map t_mapserver_room.yaml)
terrains: [t_map_goal_unknown.yaml]
vehicles: [uwv]
output: out
