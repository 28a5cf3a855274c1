# paper_circle (configs/paper_circle.yaml) under a 0.3 m/s current flowing towards 60 deg,
# nominal plant, with the current-compensating law (docs/theory.md sec. 9): a current
# observer (both poles at -0.05 1/s) and the crab-angle approach angle. verify certifies
# V_T = V1 + beta W_o along the run (constant current up to design.current_max).
vessel:
  model: supply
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
  # Largest current certified [m/s]; the estimate is saturated smoothly to 1.2x this.
  current_max: 0.5
  # Constant current: verify certifies convergence (pass). A bound > 0 gives the
  # ultimate bound of sec. 9.6 instead (bounded).
  current_rate_max: 0.0
  observer: {bandwidth: 0.05, zeta: 1.0}
  # Integral action of the velocity loop (sec. 9.11): a body-frame force-bias observer,
  # both poles at -0.2 1/s (30x the yaw rate on the circle, 2/300 rad/s); the law
  # subtracts the estimate, saturated per axis below 1.2 x 0.3 of the force capacity.
  bias_observer: {enabled: true, bandwidth: 0.2, zeta: 1.0, force_max: 0.3}
simulation:
  law: feedforward_current
  t_final: 400.0
  output_rate: 2.0
  initial: {x: -650.0, y: 0.0, psi_deg: 0.0, u: 2.0, v: 0.0, r: 0.0}
  plant:
    model: nominal
    current: {speed: 0.3, direction_deg: 60.0}
verify:
  grid_points: 1001
  samples: 20000
