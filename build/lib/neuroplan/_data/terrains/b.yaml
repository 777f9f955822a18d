# Terrain (b): a U-trap (SPEC §7). Paper source: ref. [51]; exact map not recoverable.
name: b
box: [0, 10, 0, 10]
inflation: 0.25
obstacles:
  - rect: [6.0, 6.3, 3.0, 7.0]
  - rect: [4.0, 6.3, 6.7, 7.0]
  - rect: [4.0, 6.3, 3.0, 3.3]
  - polygon: [[2, 8], [3, 8], [3.8, 9.2], [2.8, 9.2]]
  - rect: [7.5, 8.5, 0.5, 2.0]
starts: [[1, 5, 0], [1, 2, 0.7853981633974483]]
goal: [9, 5, 0]
free_space: []
