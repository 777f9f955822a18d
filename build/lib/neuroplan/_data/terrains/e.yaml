# Terrain (e): a harder office, modifying (a) (SPEC §7).
name: e
box: [0, 10, 0, 8]
inflation: 0.2
obstacles:
  - rect: [3.0, 3.3, 0, 6.2]
  - rect: [6.5, 6.8, 1.8, 8]
  - rect: [1.0, 2.0, 5.5, 6.5]
  - rect: [8.0, 9.0, 5.0, 6.0]
  - polygon: [[4.2, 3.0], [5.2, 3.0], [5.8, 4.5], [4.8, 4.5]]
starts: [[1, 1, 0], [1, 7, -1.5707963267948966]]
goal: [9, 1, 0]
free_space: []
