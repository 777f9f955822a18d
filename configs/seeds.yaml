# NDP's spread over CNO's random streams (REPRODUCTION.md, issue 13): the paper's terrains (b) and
# (e), both vehicles, both starts, seeds 1-3 beside the paper's seed 0 (results/paper). 24 runs,
# about 2 min on 2 cores: `neuroplan run configs/seeds.yaml`, then compare results/seeds/metrics.csv
# with results/paper/metrics.csv.
experiment: seeds
terrains: [b, e]
vehicles: [uwv, asv]
planners: [ndp]
starts: [0, 1]
seeds: [1, 2, 3]
output: ../results
