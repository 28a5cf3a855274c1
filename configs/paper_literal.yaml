# The paper as printed (sec. 2-3): gamma = 1 (metres against radians in V), mu = 1,
# the law u = K nu + B^-1(phi_dot - (P^-1 Kz z + P^-1 L^T)/2), Kz from C.3, and the printed
# approach angle delta = +asin(theta_a y1/(|y1| + eps)) - beta. pfctl verify does not
# certify it (docs/theory.md sec. 6): K nu pulls the speed to zero while phi(0) != 0, the
# +asin sign points the vessel away from the path, and gamma = mu = 1 make the loop stiff.
# Sampled-data certificate: not certified at any period. The continuous law already fails
# (C.1, sec. 6.8) and the whole-loop check is of the feedforward law; only the velocity
# loop's T_max is recorded (13.2 s without delay, 3.65 s with one sample of delay).
vessel:
  model: supply
  # Ideal thrusters (the lag certificate of docs/theory.md sec. 6.9 is for the feedforward
  # law; verify names a lag here as uncovered).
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
  gamma: 1.0
  u_d: 2.0
  v_d: 0.0
  approach_sign: paper
design:
  parameter: {min: 0.5, max: 2.8}
  objective: max_decay
  input_bound: {fraction: 0.5, velocity_error: [0.5, 0.2, 0.01]}
  mu: 1.0
  kz: {mode: c3}
  R_y: 1000.0
  R_s: 100.0
simulation:
  law: paper
  t_final: 400.0
  output_rate: 2.0
  initial: {x: -650.0, y: 0.0, psi_deg: 0.0, u: 2.0, v: 0.0, r: 0.0}
  plant: {model: nominal}
  max_cross_track: 5000.0
  # The paper assumes ideal actuators: no thrust limits, so the law shows what it asks for.
  allocation: false
