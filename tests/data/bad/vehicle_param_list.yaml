# bad input: a UWV parameter given as a list
terrains: [quick]
vehicles: [v_param_list.yaml]
output: out
