# bad input: an output folder that is a regular file
terrains: [quick]
vehicles: [uwv]
output: plain_file.txt
