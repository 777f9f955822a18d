# bad vehicle for the bad-input corpus (tests/test_bad_inputs.py)
name: uwv-list
model: uwv
params: {r: [0.05, 0.05], b: 0.15, d: 0.0, m_c: 4.0, m_w: 0.2, I_c: 0.04, I_w: 5.0e-4, I_m: 2.5e-4}
bounds: {tau_max: [0.1, 0.1], nu_min: [-10.0, -10.0], nu_max: [10.0, 10.0]}
footprint: 0.2
horizon: {h: 0.1, T: 2.0, Tc: 0.5, Tp: 120.0}
