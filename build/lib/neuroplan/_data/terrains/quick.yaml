# A small test terrain for configs/quick.yaml: one room with a pillar, a short route.
name: quick
box: [0, 4, 0, 3]
inflation: 0.2
obstacles:
  - rect: [1.8, 2.2, 1.9, 3.0]
starts: [[0.7, 1.0, 0.0]]
goal: [3.0, 1.2, 0.0]
free_space: []
