# pfctl starter spec: edit, then run
#   pfctl design this.yaml && pfctl simulate results/<stem> && pfctl verify results/<stem>
# Units: SI and radians; a key ending in _deg takes degrees instead (e.g. psi_deg).
# Every key is documented in docs/spec.md; unknown keys are refused.
vessel:
  model: supply            # Fossen's MSS supply vessel (76.2 m); or custom with M, D0, D1
path:
  type: circle             # straight | circle | lawnmower | waypoints
  center: [0.0, 0.0]       # [m] north, east
  radius: 300.0            # [m]
  direction: cw            # cw | ccw seen from above
guidance:                  # kinematic law (paper sec. 3.3, corrected)
  K1: 0.1                  # virtual-target gain [1/s]
  K2: 0.03                 # heading-error gain [1/s]
  theta_a: 1.0             # approach-angle amplitude, 0 < theta_a <= 1
  eps: 20.0                # approach-angle length scale [m]
  gamma: 1.0e-4            # heading weight in V [1/m^2]
  u_d: 2.0                 # desired surge speed [m/s]
design:
  parameter: {min: 0.5, max: 2.8}   # surge-speed range covered by the LMIs [m/s]
  objective: max_decay     # feasible | max_decay | input_bound
  input_bound: {fraction: 0.5, velocity_error: [0.5, 0.2, 0.01]}
  mu: 1.0e4                # weight of z^T P z in V1 [m^2]
  kz: {mode: zero}         # c3 | zero | given
simulation:
  law: feedforward         # feedforward (certified) | paper (as printed)
  t_final: 400.0           # [s]
  initial: {x: -650.0, y: 0.0, psi_deg: 0.0, u: 2.0}
