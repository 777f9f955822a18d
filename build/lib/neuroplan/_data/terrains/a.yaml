# Terrain (a): an office (SPEC §7). Paper source: ref. [40]; exact map not recoverable.
name: a
box: [0, 10, 0, 8]
inflation: 0.25
obstacles:
  - rect: [3.0, 3.3, 0.0, 5.5]
  - rect: [6.5, 6.8, 2.5, 8.0]
  - rect: [1.0, 2.0, 5.5, 6.5]
  - rect: [4.5, 5.5, 1.0, 2.0]
  - rect: [8.0, 9.0, 5.0, 6.0]
starts: [[1, 1, 0], [1, 7, -1.5707963267948966]]
goal: [9, 1.5, 0]
free_space: []
