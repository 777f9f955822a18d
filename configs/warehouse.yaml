# Both vehicles on the example occupancy-grid map (terrains/warehouse.yaml, SPEC §9 rev. 2)
# with NDP and the IPOPT reference planner, both starts.
experiment: warehouse
terrains: [warehouse]
vehicles: [uwv, asv]
planners: [ndp, ipopt]
starts: [0, 1]
seeds: [0]
output: ../results
