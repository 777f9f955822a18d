experiment: paper
run: {terrain: e, vehicle: uwv, planner: dsp, start: 1, seed: 0}
terrain:
  name: e
  box: [0.0, 10.0, 0.0, 8.0]
  inflation: 0.2
  obstacles:
  - polygon:
    - [3.0, 0.0]
    - [3.3, 0.0]
    - [3.3, 6.2]
    - [3.0, 6.2]
  - polygon:
    - [6.5, 1.8]
    - [6.8, 1.8]
    - [6.8, 8.0]
    - [6.5, 8.0]
  - polygon:
    - [1.0, 5.5]
    - [2.0, 5.5]
    - [2.0, 6.5]
    - [1.0, 6.5]
  - polygon:
    - [8.0, 5.0]
    - [9.0, 5.0]
    - [9.0, 6.0]
    - [8.0, 6.0]
  - polygon:
    - [4.2, 3.0]
    - [5.2, 3.0]
    - [5.8, 4.5]
    - [4.8, 4.5]
  starts:
  - [1.0, 1.0, 0.0]
  - [1.0, 7.0, -1.5707963267948966]
  goal: [9.0, 1.0, 0.0]
  free_space: []
vehicle:
  name: uwv
  model: uwv
  params: {r: 0.05, b: 0.15, d: 0.0, m_c: 4.0, m_w: 0.2, I_c: 0.04, I_w: 0.0005, I_m: 0.00025}
  bounds:
    tau_max: [0.1, 0.1]
    nu_min: [-10.0, -10.0]
    nu_max: [10.0, 10.0]
  footprint: 0.2
  sway_clearance: 0.0
  terminal_tol: []
horizon: {h: 0.1, T: 2.0, Tc: 0.5, Tp: 120.0}
geometry: {grid_cell: 0.05, beta: 50.0, inflation_extra: 0.05, corridor_margin_extra: 0.02,
  waypoint_radius_max: 0.3, waypoint_radius_factor: 0.45, prune_waypoints: true, max_grid_cells: 4000000}
problem: {Q: 1.0, R: 0.1, P: 0.01, xi: 10.0, xi_h: 1.0, eps_h: 0.01, q_psi: 1.0, obstacle_scale: 0.1,
  jit: true, bound_tolerance: 1.0e-06, bound_margin: 0.001, S: 5.0, S_terminal: 5.0,
  rest_band: 1.5e-06, derivatives: stages, between_bounds: all, between_samples: 3,
  between_sharpness: 2000.0}
neuro: {rho: 100.0, rho_max: 1000.0, rho_growth: 10.0, rho_decrease: 0.25, eps: 1.0,
  metric: gauss_newton, curvature_floor: 1.0e-09, alpha: 1.0, regularisation: 1.0e-10,
  dual_rate: 1.0, max_steps: 8, qp_iters: 50, projection: auto, stages_from_K: 30,
  max_halvings: 10, nu_up: 4.0, lm_initial: 0.01, tol: 1.0e-06, margin: 5.0e-07}
cno: {particles: 10, max_iterations: 10, stall_iterations: 3, improve_tol: 0.0001,
  w: 0.7298, c1: 1.496, c2: 1.496, feas_tol: 1.0e-06, polish_steps: 60, polish_metric: newton,
  polish_rho_max: 100000000.0, polish_candidates: 2, polish_viol: 0.001, diversity_threshold: 0.05,
  mutation_prob: 0.2, wavelet_g: 10000.0, wavelet_zeta: 2.0, budget_s: 20.0}
procedure: {kappa: 0.1, kappa_terminal: 0.01, terminal_reach: 0.01, align_within: 0.025,
  hold_at_goal: true, success_pos: 0.05, success_psi: 0.1, rest_frac: 0.01, dense_samples: 10,
  record_solves: 3}
dsp: {n: 9, accel_factor: 1.0, rotate_within: 0.03, safe_stop: false}
ipopt: {form: stagewise, multistart: 0, max_iter: 300, tol: 1.0e-08, budget_s: 20.0}
fatrop: {multistart: 0, max_iter: 300, tol: 1.0e-08, budget_s: 20.0}
versions: {python: 3.11.7, numpy: 2.4.6, scipy: 1.17.1, casadi: 3.8.2, shapely: 2.2.0,
  pandas: 3.1.2, neuroplan: 0.1.0, git_commit: 102c9a8a4dabb4f12abe28f0e2e70c0f25715df2}
