# Terrain (d): a corridor maze (SPEC §7). Paper source: ref. [46]; exact map not recoverable.
name: d
box: [0, 10, 0, 10]
inflation: 0.5
obstacles:
  - rect: [0, 7.5, 3.0, 3.4]
  - rect: [2.5, 10, 6.4, 6.8]
  - rect: [4.8, 5.2, 0, 1.2]
  - rect: [4.8, 5.2, 5.2, 6.4]
starts: [[1, 1, 0], [8.5, 1, 1.5707963267948966]]
goal: [9, 9, 0]
free_space: []
