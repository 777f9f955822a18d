# Unmanned wheeled vehicle: differential drive with wheel-torque inputs (SPEC §1.1).
# State z = [x, y, psi, omega_r, omega_l] (m, m, rad, rad/s, rad/s); input [tau_r, tau_l] (N m).
name: uwv
model: uwv
params:
  r: 0.05        # wheel radius, m
  b: 0.15        # half track, m
  d: 0.0         # centre of mass ahead of the axle, m
  m_c: 4.0       # chassis mass, kg
  m_w: 0.2       # wheel mass, kg
  I_c: 0.04      # chassis inertia, kg m^2
  I_w: 5.0e-4    # wheel spin inertia, kg m^2
  I_m: 2.5e-4    # wheel inertia about a diameter, kg m^2
bounds:
  tau_max: [0.1, 0.1]          # |tau_r|, |tau_l| <= 0.1 N m
  nu_min: [-10.0, -10.0]       # wheel speeds, rad/s
  nu_max: [10.0, 10.0]
footprint: 0.2                 # footprint disc radius, m
sway_clearance: 0.0            # extra cell clearance for drift, m
terminal_tol: []               # extra |nu_j| <= tol terminal inequalities (none: all velocities actuated)
horizon:
  h: 0.1                       # RK4 sub-step, s
  T: 2.0                       # horizon, s (K = 20)
  Tc: 0.5                      # executed part of each plan, s
  Tp: 120.0                    # planning time limit, s
