# bad input: an output folder below a regular file (cannot be created)
terrains: [quick]
vehicles: [uwv]
output: plain_file.txt/sub
