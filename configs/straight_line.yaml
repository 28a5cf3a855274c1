# A straight track due north-east, the vessel starting 106 m to port of it heading east.
# Same vessel, guidance and design choices as paper_circle.yaml (see its comments).
# Sampled-data certificate (docs/theory.md sec. 10): T_max = 7.78 s without delay and
# 3.46 s with one sample of delay; 10 Hz certified both ways (margins 4.40e-3, 4.38e-3).
vessel:
  model: supply
  # Ideal thrusters. The lag certificate (docs/theory.md sec. 6.9) does not cover this path:
  # the tunnel thrusters idle on a straight line (K |n| n is flat at n = 0); verify names it.
  thruster_time_constant: 0.0
path:
  type: straight
  start: [0.0, 0.0]
  heading_deg: 45.0
  length: 2000.0
guidance: {K1: 0.1, K2: 0.03, theta_a: 1.0, eps: 20.0, gamma: 1.0e-4, u_d: 2.0}
design:
  parameter: {min: 0.5, max: 2.8}
  objective: max_decay
  input_bound: {fraction: 0.5, velocity_error: [0.5, 0.2, 0.01]}
  mu: 1.0e4
  kz: {mode: zero}
  R_y: 1000.0
simulation:
  law: feedforward
  t_final: 600.0
  initial: {x: 100.0, y: -50.0, psi_deg: 90.0, u: 2.0}
