# bad terrain for the bad-input corpus (tests/test_bad_inputs.py)
box: [0, 4, 0, 3]
inflation: 0.2
obstacles:
  - rect: [1.8, 2.2, 1.9, 3.0]
  - rect: [2.3, 2.45, 0.0, 3.0]
starts: [[0.7, 1.0, 0.0]]
goal: [3.0, 1.2, 0.0]

