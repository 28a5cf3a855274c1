# The Kaminer path-following controller against the industry baseline (ILOS guidance +
# PID, simulation.baseline) on the same 200 Monte Carlo scenarios of sweep_mc.yaml's kind:
# the grid axis simulation.controller is crossed with the samples, so both controllers
# see exactly the same plants, currents and starts. Writes compare.png (cross-track error
# distributions side by side), steady_state.png, histograms.png and ecdf.png.
# 400 s is about the capture alone (the steady-state window of the table, the last 300 s,
# still holds it): for steady state under current see sweep_current.yaml (900 s). The
# baseline runs with its rule-tuned defaults (pfctl.baseline, docs/theory.md sec. 7).
#   pfctl sweep configs/sweep_compare.yaml          # -> results/sweep_compare/
# Sampled-data certificate: the kaminer rows use paper_circle's design (T_max 7.78 s,
# 3.46 s with one sample of delay; 10 Hz certified); ilos_pid has no certificate at all
# (continuous or sampled). The truth-plant errors are not part of it.
base: paper_circle.yaml
description: kaminer vs ilos_pid, truth plant with +-20 % parameter errors and current
set:
  simulation.plant.model: truth
grid:
  simulation.controller: [kaminer, ilos_pid]
compare: simulation.controller
monte_carlo:
  samples: 200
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
batch_size: 100
