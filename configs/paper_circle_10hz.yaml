# paper_circle.yaml run by a sampled controller as on board: 10 Hz (sample_time 0.1 s) with
# one sample of delay (delay 0.1 s): tau is computed from the measurement at t_k = k T and
# applied, zero-order hold, from t_k + 0.1 s to t_{k+1} + 0.1 s; the target propagates as
# s_{k+1} = s_k + T s_dot_k (as pfctl_step does). Design and tuning as paper_circle.yaml.
#
# Sampled-data certificate (docs/theory.md sec. 10): with the delay fixed at 0.1 s,
# T_max = 8.02 s (velocity loop 13.1 s, whole loop at the path 8.02 s); margin at 10 Hz
# 4.37e-3 (radius 0.9956 of the whole loop against 1). verify checks sample_time <= T_max
# and V1 at the 4001 sample instants (it rises once, by < 1 %, where y1 changes sign).
#   pfctl design configs/paper_circle_10hz.yaml --out results/circle10 && \
#   pfctl simulate results/circle10 --no-plot && pfctl verify results/circle10
vessel:
  model: supply
  # Ideal thrusters: the lag certificate (docs/theory.md sec. 6.9, T_lag_max = 23.28 s) is
  # for the continuous law, not combined with the hold here.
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
  sample_time: 0.1     # [s], 10 Hz
  delay: 0.1           # [s], one sample
  law: feedforward
  t_final: 400.0
  output_rate: 2.0
  initial: {x: -650.0, y: 0.0, psi_deg: 0.0, u: 2.0, v: 0.0, r: 0.0}
  plant: {model: nominal}
verify:
  grid_points: 1001
  samples: 20000
