# A lawn-mower survey (the paper's introduction): four 600 m tracks 200 m apart, joined by
# half-circle turns of radius 100 m (curvature piecewise constant: 0 and +-1/100 1/m).
# Turning at 2 m/s on a 100 m radius asks r = 0.02 rad/s (1.1 deg/s), near what the
# vessel can do; gains as in paper_circle.yaml.
# Sampled-data certificate (docs/theory.md sec. 10): T_max = 7.77 s without delay and
# 3.45 s with one sample of delay (the 100 m turns bind); 10 Hz certified both ways
# (margins 4.31e-3, 4.29e-3).
vessel:
  model: supply
  # Ideal thrusters. The lag certificate (docs/theory.md sec. 6.9) does not cover this path:
  # the tunnel thrusters idle on its straight lines (K |n| n is flat at n = 0); verify names it.
  thruster_time_constant: 0.0
path:
  type: lawnmower
  start: [0.0, 0.0]
  heading_deg: 0.0
  track_length: 600.0
  spacing: 200.0
  n_tracks: 4
  side: starboard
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
  t_final: 1800.0
  initial: {x: -50.0, y: -40.0, psi_deg: 20.0, u: 2.0}
