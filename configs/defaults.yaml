# Planner defaults (SPEC §2–§4). Every section may be overridden per experiment with dotted
# keys (overrides: {cno.particles: 20, horizon.Tc: 0.5}). The same defaults serve every
# terrain of a vehicle: nothing here is tuned per terrain.
geometry:
  grid_cell: 0.05              # m, grid edge (SPEC §2)
  beta: 50.0                   # 1/m, smooth max/min sharpness of G (SPEC §2.1)
  inflation_extra: 0.05        # m, e = max(inflation, c + m_s + inflation_extra)
  corridor_margin_extra: 0.02  # m, corridors first grow by m_s + this
  waypoint_radius_max: 0.3     # m
  waypoint_radius_factor: 0.45 # r_j = min(max, factor * distance to nearest other waypoint)
  prune_waypoints: true        # drop a waypoint whose neighbours see each other (bunched waypoints at rounded corners)
  max_grid_cells: 4000000      # refuse a box whose grid would exceed this many cells
problem:
  Q: 1.0                       # position weight (Q = Q I2)
  R: 0.1                       # normalised-velocity weight
  P: 0.01                      # normalised-input weight
  xi: 10.0                     # terminal position weight
  xi_h: 1.0                    # heading part of the navigation function
  eps_h: 0.01                  # m, smoothing of the heading term
  q_psi: 1.0                   # terminal-problem heading weight
  obstacle_scale: 0.1          # m; G is divided by this (constraints of unit size)
  jit: true                    # compile the problem functions to C (gcc), cached in ~/.cache/neuroplan
  # SPEC's velocity bounds with the feasibility tolerance (cno.feas_tol) taken inside every non-zero one
  # at the nodes, as a fraction of each velocity's scale: a point feasible to the tolerance keeps the
  # exact bound there, which the Procedure and the verifier check to 1e-9 (zero bounds: none)
  bound_tolerance: 1.0e-6
  # actuated velocities whose rates depend on the state (the ASV's surge and yaw rate) held this far inside
  # their bounds at the samples between the nodes (not at the nodes), so that they hold at the dense check's
  # samples too (SPEC §3 rev. 2 "by a margin"; measured in problems/horizon.py and docs/guide/design.md); still a
  # relaxation of SPEC's exact bounds between the nodes: unfinished work (0 needs the dense samples as rows)
  bound_margin: 1.0e-3
  S: 5.0                       # input-rate weight of J, problem (4) (SPEC §3 rev. 2; docs/guide/design.md: the trade-off)
  S_terminal: 5.0              # input-rate weight of problem (5) (SPEC: J's term only; docs/guide/design.md: the trade-off)
  rest_band: 1.5e-6            # (4e) one-sided for a velocity at rest on its bound (ASV surge): 0 <= u_K / s <= this (> 2 neuro.margin)
  # derivatives of the single-shooting problem: stages (one stage's functions mapped over the horizon and
  # the rollout's chain rule, generated code independent of K) | single (the whole rollout differentiated as
  # one expression, C growing like K^2); the same numbers to rounding (problems/shooting_derivatives.py)
  derivatives: stages
  # (4c) between the nodes, for the velocities whose rate depends on the state (the ASV's; the UWV's wheel
  # speeds, with params.d = 0, are affine in time within a sub-step): none | unactuated | all, at
  # between_samples - 1 interior samples of every sub-step (3: at h/3 and 2h/3; 2: the midpoint; 1: none)
  between_bounds: all
  between_samples: 3
  # the rows of a sub-step's samples as one smooth max per velocity and side, of this sharpness (of the scaled
  # rows; it adds at most ln(samples - 1)/this inside the bound): rows at samples sharing one input are nearly
  # dependent where a bound is ridden (problems/horizon.py); 0: one row per sample
  between_sharpness: 2000.0
neuro:
  rho: 100.0                   # augmented-Lagrangian penalty (on scaled constraints), initial value
  rho_max: 1000.0              # adaptive rho: upper limit
  rho_growth: 10.0             # adaptive rho: factor after a full step that did not cut the violation enough
  rho_decrease: 0.25           # adaptive rho: the violation must fall below this fraction per step
  eps: 1.0                     # time constant epsilon of model (3), neuronal seconds
  metric: gauss_newton         # gauss_newton | newton | identity
  curvature_floor: 1.0e-9      # newton metric: eigenvalues of the Lagrangian's Hessian mirrored, floored at this x the largest
  alpha: 1.0                   # gain alpha of model (3)
  regularisation: 1.0e-10      # added to the metric's diagonal (relative to its largest entry)
  dual_rate: 1.0               # dual layer rate relative to the primal layer (1: the multipliers of the linearised step)
  max_steps: 8                 # neuronal-time budget per run to equilibrium, in Euler steps (CNO then re-seeds; the best is polished)
  qp_iters: 50                 # semismooth-Newton passes of the metric projection per step (until its active set settles)
  projection: auto             # the Gauss-Newton projection's linear algebra: dense (a Cholesky factor per pass, O(K^3)) | stages (a Riccati recursion, O(K); only with metric gauss_newton and problem.derivatives stages, else dense) | auto
  stages_from_K: 30            # auto: stages from this horizon length K on (docs/guide/design.md: the crossover measured)
  max_halvings: 10             # step control: Euler step halvings before a model stays put
  nu_up: 4.0                   # Levenberg-Marquardt growth after a shortened step
  lm_initial: 0.01             # Levenberg-Marquardt weight at the start of a run (relative)
  tol: 1.0e-6                  # stop when the KKT residual (natural residual, violation, complementarity) and ||eps x'|| are below this
  margin: 5.0e-7               # the models aim at g <= -margin and stop within it: returned points keep g <= 0 exactly (<= tol/2)
cno:
  particles: 10                # M
  max_iterations: 10           # k_max
  stall_iterations: 3          # S: stop after S iterations without improvement
  improve_tol: 1.0e-4          # an improvement of the global best smaller than this (relative; of its violation while none is feasible) does not count
  w: 0.7298
  c1: 1.496
  c2: 1.496
  feas_tol: 1.0e-6             # max scaled violation of a feasible point (SPEC §4.2)
  polish_steps: 60             # final polish: Euler steps of the best model alone until its KKT residual <= neuro.tol (docs/guide/design.md: why 60)
  polish_metric: newton        # the polish's metric (newton: exact Hessian of the Lagrangian; see solvers/cno.py)
  polish_rho_max: 1.0e+8       # the polish settles the whole state (dual layer too); rho adapts up to this meanwhile
  polish_candidates: 2         # polish the best model and up to this - 1 models of the last run with a lower objective (docs/guide/design.md: why)
  polish_viol: 1.0e-3          # ... whose scaled violation is within this
  diversity_threshold: 0.05    # wavelet mutation below this mean distance to p_g
  mutation_prob: 0.2           # p_m
  wavelet_g: 10000.0
  wavelet_zeta: 2.0
  budget_s: 20.0               # wall-clock budget per solve; best feasible point or backup on expiry
procedure:
  kappa: 0.1                   # heading weight of the smooth progress V_s = D + kappa (D - d.[cos psi, sin psi]) of (4g)
  kappa_terminal: 0.01         # m, terminal progress D + 2 kappa_terminal (1 - cos(psi - psi_d)) of (5)'s (4g)
  terminal_reach: 0.01         # m; terminal auxiliary control drives to p_d beyond this, else turns to psi_d
  align_within: 0.025          # m; (5) faces and reaches p_d while the backup's rest point is beyond success_pos, until within this
  # the terminal phase executes the backup without solving (5) again once the backup comes to rest at the
  # goal (its rest state passes the success test): re-planning inside the tolerance only puts off the rest
  hold_at_goal: true
  success_pos: 0.05            # m
  success_psi: 0.1             # rad
  rest_frac: 0.01              # at rest: every velocity within this fraction of its bound
  dense_samples: 10            # points per sub-step for the dense feasibility check
  record_solves: 3             # record neuronal states of the first N solves (and the terminal one)
dsp:
  n: 9                         # n x n command grid
  accel_factor: 1.0            # nominal accelerations = factor x bound-derived accelerations
  rotate_within: 0.03          # m; in the terminal phase within this of p_d only turns in place are sampled
  safe_stop: false             # keep only commands after which braking is collision-free (DWA's admissible velocities; docs/guide/design.md)
ipopt:
  # the NLP IPOPT solves: stagewise (the multiple-shooting form FATROP solves, states as variables,
  # a few MB of generated C) | single (the single-shooting form NDP solves, tens of MB of C per problem)
  form: stagewise
  multistart: 0                # S extra random starts
  max_iter: 300
  tol: 1.0e-8
  budget_s: 20.0
fatrop:                        # SPEC §4.5 rev. 3: planner fatrop, the stage-wise form solved by CasADi's FATROP
  multistart: 0                # S extra random starts
  max_iter: 300
  tol: 1.0e-8                  # on FATROP's scaled KKT error (as ipopt.tol on IPOPT's)
  budget_s: 20.0               # s, wall clock per solve (Procedure 1's budget; FATROP stops by max_iter)
