# bad input: an unknown key with a newline in it (must stay one line)
"bogus\nkey": 1
terrains: [quick]
vehicles: [uwv]
output: out
