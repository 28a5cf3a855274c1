# Ocean current (issue 12): the current-compensating law against the fairly tuned ILOS +
# PID baseline (pfctl.baseline: Delta = 1 ship length, sigma = U/2, heading PID by pole
# placement; docs/theory.md sec. 7) and today's feedforward law, on the same 500 scenarios
# of paper_circle.yaml: truth plant, +-20 % errors on every diagonal inertia and damping
# coefficient (as sweep_mc.yaml), random starts, a constant current of up to 0.5 m/s from
# any direction, 900 s, so that the last 300 s are at steady state.
# The variants axis `controller` crosses the three controllers with the same samples (the
# Monte Carlo draws do not depend on the axes). Each variant is a set of spec overrides:
#   compensating  simulation.law: feedforward_current with its force-bias observer (integral
#                 action of the velocity loop, docs/theory.md sec. 9.11; bandwidth 0.2 1/s)
#   ilos_pid      simulation.controller: ilos_pid
#   feedforward   simulation.law: feedforward (today's law)
# The table has the steady-state |y1| (max over the last 300 s) and the capture time
# (first time within 5 m) per scenario; summary.json and the printed summary give their median
# and p95 per controller; steady_state.png draws their ECDFs side by side.
#   pfctl sweep configs/sweep_current.yaml         # -> results/sweep_current/
base: paper_circle.yaml
description: current up to 0.5 m/s, compensating law vs ILOS + PID vs feedforward, 900 s
set:
  simulation.plant.model: truth
  simulation.t_final: 900.0
variants:
  controller:
    compensating: {simulation.law: feedforward_current, design.bias_observer.enabled: true}
    ilos_pid: {simulation.controller: ilos_pid}
    feedforward: {simulation.law: feedforward}
compare: controller
monte_carlo:
  samples: 500
  seed: 2012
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
    simulation.plant.current.speed: {dist: uniform, low: 0.0, high: 0.5}
    simulation.plant.current.direction_deg: {dist: uniform, low: 0.0, high: 360.0}
batch_size: 100
