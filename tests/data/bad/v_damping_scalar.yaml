# bad vehicle for the bad-input corpus (tests/test_bad_inputs.py)
name: asv
model: asv
params:
  m11: 25.8
  m22: 33.8
  m33: 2.76
  d11: 12.0
  d22: [17.0, 4.5]
  d33: [0.5, 0.1]
  delta: 1.0e-3
bounds:
  tau_max: [8.0, 1.0]
  nu_min: [-0.002, -0.2, -0.5]
  nu_max: [0.5, 0.2, 0.5]
footprint: 0.3
sway_clearance: 0.02
terminal_tol: [[1, 0.005]]
horizon:
  h: 0.3
  T: 6.0
  Tc: 1.5
  Tp: 300.0
