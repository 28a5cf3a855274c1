# The paper's circle capture (configs/paper_circle.yaml) with an uncertain model: the
# added mass in surge and in sway/yaw and the yaw damping are known only to within a box.
# The controller uses the nominal values; the gains must not depend on the unmeasured q.
#
# Because q enters the inertia M, the closed loop M(q)^-1 (-D + B_u K) is not affine in q
# and the corners of the box do not bound it. pfctl then designs C.2 and C.3 in descriptor
# form, M z' = (-D + B_u K) z, which is affine in (M, D): the corners do bound that
# (docs/theory.md sec. 5.8). `pfctl verify` rechecks that certificate from the file and
# checks C.2 and C.3 on a grid with interior q. What is certified: C.2 and C.3 on the whole
# box; V1dot <= 0 along the run for the plant at the nominal q (the run below). A plant
# elsewhere in the box (plant: {model: truth, M_scale: ...}) gets verify's bounded verdict,
# because the feedforward uses the nominal M and D.
#
# The numbers (Fossen's MSS supply vessel, SI): added mass a11 = 7.644e5 kg,
# a22 = 5.341e6 kg, a23 = -3.402e7 kg m, a33 = 2.275e9 kg m^2; yaw damping
# D0[2,2] = 3.850e8 N m s. Each scalar q is a fraction of its nominal value:
# M(q) = M + q1 * dM_surge + q2 * dM_sway_yaw, D(p, q) = D0 + p D1 + q3 * dD_yaw.
# Everything else as in paper_circle.yaml (how those gains were chosen is said there).
# Sampled-data certificate (docs/theory.md sec. 10): T_max = 6.71 s without delay and
# 2.88 s with one sample of delay; 10 Hz certified both ways (margins 4.28e-3, 4.26e-3).
# The velocity loop is checked on the p lines through every corner of the q box; the
# interior of the q box and the local whole-loop check (nominal q) are not covered by a
# bound (sec. 10.5).
vessel:
  model: supply
  # Ideal thrusters. The lag certificate (docs/theory.md sec. 6.9) holds up to a common time
  # constant T_lag_max = 22.69 s (q corners), locally near the path; 1 s is covered.
  thruster_time_constant: 0.0
  uncertainty:
    - name: surge_added_mass          # +-30 % of a11
      M_coef: [[7.644e5, 0, 0], [0, 0, 0], [0, 0, 0]]
      min: -0.3
      max: 0.3
      nominal: 0.0
    - name: sway_yaw_added_mass       # +-20 % of the sway-yaw block of M_A
      M_coef: [[0, 0, 0], [0, 5.3412e6, -3.40157e7], [0, -3.40157e7, 2.27496e9]]
      min: -0.2
      max: 0.2
      nominal: 0.0
    - name: yaw_damping               # +-20 % of D0[2,2]
      D_coef: [[0, 0, 0], [0, 0, 0], [0, 0, 3.85007e8]]
      min: -0.2
      max: 0.2
      nominal: 0.0
path:
  type: circle
  center: [0.0, 0.0]
  radius: 300.0
  direction: cw
guidance:
  K1: 0.1
  K2: 0.03
  theta_a: 1.0
  eps: 20.0
  gamma: 1.0e-4
  u_d: 2.0
  v_d: 0.0
design:
  parameter: {min: 0.5, max: 2.8}
  objective: max_decay
  input_bound: {fraction: 0.5, velocity_error: [0.5, 0.2, 0.01]}
  mu: 1.0e4
  kz: {mode: zero}
  R_y: 1000.0
  R_s: 100.0
simulation:
  law: feedforward
  t_final: 400.0
  output_rate: 2.0
  initial: {x: -650.0, y: 0.0, psi_deg: 0.0, u: 2.0, v: 0.0, r: 0.0}
  plant: {model: nominal}
verify:
  grid_points: 1001
  samples: 20000
