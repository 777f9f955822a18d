# bad input: a directory where a terrain file belongs
terrains: [a_folder/]
vehicles: [uwv]
output: out
