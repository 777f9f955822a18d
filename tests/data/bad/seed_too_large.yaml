# bad input: a seed beyond 2**63 - 1
terrains: [quick]
vehicles: [uwv]
seeds: [100000000000000000000000]
output: out
