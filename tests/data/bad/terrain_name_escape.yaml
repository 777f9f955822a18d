# bad input: a terrain name that would put run folders outside the output root
terrains: [t_name_escape.yaml]
vehicles: [uwv]
output: out
