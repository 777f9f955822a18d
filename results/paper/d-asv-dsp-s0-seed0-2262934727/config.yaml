experiment: paper
run: {terrain: d, vehicle: asv, planner: dsp, start: 0, seed: 0}
terrain:
  name: d
  box: [0.0, 10.0, 0.0, 10.0]
  inflation: 0.5
  obstacles:
  - polygon:
    - [0.0, 3.0]
    - [7.5, 3.0]
    - [7.5, 3.4]
    - [0.0, 3.4]
  - polygon:
    - [2.5, 6.4]
    - [10.0, 6.4]
    - [10.0, 6.8]
    - [2.5, 6.8]
  - polygon:
    - [4.8, 0.0]
    - [5.2, 0.0]
    - [5.2, 1.2]
    - [4.8, 1.2]
  - polygon:
    - [4.8, 5.2]
    - [5.2, 5.2]
    - [5.2, 6.4]
    - [4.8, 6.4]
  starts:
  - [1.0, 1.0, 0.0]
  - [8.5, 1.0, 1.5707963267948966]
  goal: [9.0, 9.0, 0.0]
  free_space: []
vehicle:
  name: asv
  model: asv
  params:
    m11: 25.8
    m22: 33.8
    m33: 2.76
    d11: [12.0, 2.5]
    d22: [17.0, 4.5]
    d33: [0.5, 0.1]
    delta: 0.001
  bounds:
    tau_max: [8.0, 1.0]
    nu_min: [-0.002, -0.2, -0.5]
    nu_max: [0.5, 0.2, 0.5]
  footprint: 0.3
  sway_clearance: 0.02
  terminal_tol:
  - [1, 0.005]
horizon: {h: 0.3, T: 6.0, Tc: 1.5, Tp: 300.0}
geometry: {grid_cell: 0.05, beta: 50.0, inflation_extra: 0.05, corridor_margin_extra: 0.02,
  waypoint_radius_max: 0.3, waypoint_radius_factor: 0.45, max_grid_cells: 4000000}
problem: {Q: 1.0, R: 0.1, P: 0.01, xi: 10.0, xi_h: 1.0, eps_h: 0.01, q_psi: 1.0, obstacle_scale: 0.1,
  jit: true, bound_margin: 0.002}
neuro: {rho: 100.0, eps: 1.0, metric: gauss_newton, alpha: 1.0, regularisation: 1.0e-06,
  dual_rate: 1.0, max_steps: 60, tol: 1.0e-06, record: true}
cno: {particles: 10, max_iterations: 10, stall_iterations: 3, improve_tol: 0.0001,
  w: 0.7298, c1: 1.496, c2: 1.496, feas_tol: 0.001, diversity_threshold: 0.05, mutation_prob: 0.2,
  wavelet_g: 10000.0, wavelet_zeta: 2.0, budget_s: 20.0}
procedure: {kappa: 0.1, kappa_terminal: 0.01, terminal_reach: 0.01, success_pos: 0.05,
  success_psi: 0.1, rest_frac: 0.01, dense_samples: 10, record_solves: 3}
dsp: {n: 9, accel_factor: 1.0}
ipopt: {multistart: 0, max_iter: 300, tol: 1.0e-08, budget_s: 20.0}
versions: {python: 3.11.7, numpy: 2.4.6, scipy: 1.17.1, casadi: 3.8.2, shapely: 2.2.0,
  pandas: 3.1.2, neuroplan: 0.1.0, git_commit: 3d2ac3c8faee9281ef3759afcea51d94f7fc28be}
