# A quick end-to-end experiment: one UWV and one ASV case on a small terrain.
# Used by the tests (tests/test_end_to_end.py) and as a smoke test of the whole pipeline.
experiment: quick
terrains: [quick]
vehicles: [uwv, asv]
planners: [ndp]
starts: [0]
seeds: [0]
output: ../results
overrides:
  cno.particles: 4
  cno.max_iterations: 2
  horizon.Tp: 120.0
