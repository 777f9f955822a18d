# bad input: vehicle horizon as a list, not a mapping
terrains: [quick]
vehicles: [v_horizon_list.yaml]
output: out
