# Monte Carlo of the paper's circle capture (paper_circle.yaml), 1000 scenarios, one design:
# the truth plant (rigid-body and added-mass Coriolis) with +-20 % errors on every diagonal
# inertia and damping coefficient the controller does not know, a random start around the
# nominal one (350 m outside the circle, heading north) and a current of up to 0.3 m/s
# from any direction. The same seed gives the same table.
# rtol 1e-8 (not the default 1e-6): verify's derivative check compares the recorded V1dot
# with V1's increments between 2 Hz samples; at 1e-6 the integration error alone made 2 of
# the 1000 runs miss its 2 % tolerance (3.4 % at worst), at 1e-8 the worst is 5e-4.
#   pfctl sweep configs/sweep_mc.yaml               # -> results/sweep_mc/
# Sampled-data certificate: the design is paper_circle's (T_max 7.78 s, 3.46 s with one
# sample of delay; 10 Hz certified). The truth-plant errors and the current of the Monte
# Carlo runs are not part of it (as for the continuous certificate).
base: paper_circle.yaml
description: circle capture, truth plant with +-20 % parameter errors, current, start offsets
set:
  simulation.plant.model: truth
  simulation.rtol: 1.0e-8
  simulation.atol: 1.0e-10
monte_carlo:
  samples: 1000
  seed: 2005
  parameters:
    simulation.plant.M_scale[0]: {dist: uniform, low: 0.8, high: 1.2}
    simulation.plant.M_scale[1]: {dist: uniform, low: 0.8, high: 1.2}
    simulation.plant.M_scale[2]: {dist: uniform, low: 0.8, high: 1.2}
    simulation.plant.D_scale[0]: {dist: uniform, low: 0.8, high: 1.2}
    simulation.plant.D_scale[1]: {dist: uniform, low: 0.8, high: 1.2}
    simulation.plant.D_scale[2]: {dist: uniform, low: 0.8, high: 1.2}
    simulation.initial.x: {dist: uniform, low: -700.0, high: -600.0}
    simulation.initial.y: {dist: uniform, low: -100.0, high: 100.0}
    simulation.initial.psi_deg: {dist: uniform, low: -30.0, high: 30.0}
    simulation.plant.current.speed: {dist: uniform, low: 0.0, high: 0.3}
    simulation.plant.current.direction_deg: {dist: uniform, low: 0.0, high: 360.0}
batch_size: 125
