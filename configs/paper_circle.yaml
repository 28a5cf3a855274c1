# The paper's experiment (sec. 3.4, Figs. 2-3) with the corrected design:
# capture a circle of radius 300 m from 350 m outside it with Fossen's supply vessel.
#
# How the gains were chosen (docs/theory.md sec. 7):
# - u_d = 2 m/s keeps the model valid (U < 3 m/s) and closes 350 m in under 3 minutes.
# - eps = 20 m with theta_a = 1 starts the approach angle at asin(350/370) = 71 deg and
#   keeps the commanded turn rate within what a 76 m vessel can do (about 1 deg/s).
# - gamma = 1e-4 1/m^2 weighs 1 rad of heading error like 100 m of cross-track error: the
#   coupling -gamma y1 V_d sigma is bounded by 0.07 rad/s at 350 m and the run asks at most
#   0.011 rad/s of it.
# - K2 = 0.03 1/s: heading-error time constant ~30 s, slower than the velocity loop.
# - mu = 1e4 m^2 keeps the coupling force P^-1 L^T / (2 mu) within the thrusters.
# - Kz = 0 (enough for the feedforward law: V1_dot = W - z^T (Kz - mu(PF + F^T P)) z < 0).
#   The C.3 Kz is still solved and recorded; with mu = 1e4 it is of order 1e15 and would
#   saturate every thruster if used in the law.
# - The design model is Fossen's full linear maneuvering model (docs/theory.md sec. 2.1): at
#   u_d = 2 m/s the vessel is open-loop unstable (+0.0030 1/s). Redesigned on it, with the
#   same knobs: alpha* = 0.1156 1/s (0.1269 on the paper's rigid-body-only D1).
# - Sampled-data certificate (docs/theory.md sec. 10): T_max = 7.78 s without delay and
#   3.46 s with one sample of delay; 10 Hz is certified both ways (margins 4.39e-3 and
#   4.37e-3). configs/paper_circle_10hz.yaml runs it at 10 Hz with 0.1 s of delay.
vessel:
  model: supply
  # Ideal thrusters. The thruster-lag certificate (docs/theory.md sec. 6.9) holds for a
  # common shaft-speed time constant up to T_lag_max = 23.28 s (whole loop at the path; the
  # velocity loop alone 43.03 s), so the real vessel's 1 s (the supply default) is certified
  # locally, near the path; away from it verify checks a lagged run as bounded.
  thruster_time_constant: 0.0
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
