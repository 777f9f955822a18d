# bad input: a vehicle name that would put run folders outside the output root
terrains: [quick]
vehicles: [v_name_escape.yaml]
output: out
