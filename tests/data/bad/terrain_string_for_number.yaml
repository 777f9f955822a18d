# bad input: terrain inflation given as a string
terrains: [t_string_for_number.yaml]
vehicles: [uwv]
output: out
