# Terrain (c): clutter (SPEC §7). Paper source: ref. [26]; exact map not recoverable.
name: c
box: [0, 10, 0, 10]
inflation: 0.5
obstacles:
  - rect: [2, 3, 2, 4]
  - rect: [2.5, 4, 6, 7]
  - rect: [5, 6, 3.5, 5.5]
  - rect: [7, 8.5, 6.5, 7.5]
  - rect: [6.5, 7.5, 1, 2.5]
  - polygon: [[4, 0], [5, 0], [6, 2], [5, 2]]
  - polygon: [[0.5, 8], [1.5, 8], [2, 9.5], [1, 9.5]]
starts: [[0.7, 0.7, 0], [0.7, 5, 0]]
goal: [9.3, 9.3, 1.5707963267948966]
free_space: []
