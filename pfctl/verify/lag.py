"""The thruster-lag check: the run's time constant against ``T_lag_max``, rechecked without
a solver (docs/theory.md sec. 6.9)."""

from __future__ import annotations

import numpy as np

from ..design import lag, sampled, scan
from .checks import BOUNDED, FAIL, PASS, Check

NAME = "thruster lag certificate"
NAME_UNCOVERED = "thruster lag (not certified)"


def _force_gap(sim: dict, sim_attrs: dict) -> float:
    tau, tau_cmd = np.asarray(sim["tau"], float), np.asarray(sim["tau_cmd"], float)
    cap = np.asarray(sim_attrs["tau_max"], float)
    return float(np.max(np.abs(tau - tau_cmd) / cap)) if len(tau) else 0.0


def check_thruster_lag(spec, design, ves, law, path, sim: dict, sim_attrs: dict) -> Check:
    """``pass`` iff the common shaft-speed time constant ``T`` satisfies ``T <= T_lag_max``
    and the certificate holds at ``T``: the velocity-error loop with the lag has a common
    Lyapunov matrix at the vertices (the design's ``lag_X`` or the solver-free centre
    matrix, rechecked here) and the whole loop with the lag, linearized at the path, has a
    negative spectral abscissa at every curvature of the path (recomputed here, as is
    ``T_loc``; ``T_vel`` is the design's root finding on the LMI margin, ``lag_T_max_velocity``).

    What this certifies is local: exponential stability of the lagged loop near the path
    (as for sampled data, sec. 10.4). Away from the path ``V1`` is not a Lyapunov function
    of the lagged loop; "V1 along trajectory" checks the run as bounded, with the force
    error ``M^-1 (tau - tau_cmd)`` in the measured ``d``.

    ``fail`` ("refused") for ``T > T_lag_max`` or a failed recheck; ``bounded`` and named
    "not certified" where the certificate does not apply: unequal time constants, another
    law or controller (no whole-loop linearization), the truth plant or a current (the
    linearization is of the design model, and with a current the path point is not an
    equilibrium), a sampled-data run (not combined with
    the hold), a thruster idle on the path (the
    thrust curve ``K |n| n`` is flat at ``n = 0``: no linearization) or saturated there.
    """
    tc = np.asarray(ves.thrusters.time_constant, float)
    T = float(tc.max())
    gap = _force_gap(sim, sim_attrs)
    a = design.attrs
    detail: dict = {"time_constant": T, "max_force_gap_over_capacity": gap}
    s_sim = spec.simulation
    whole = s_sim.controller == "kaminer" and s_sim.law == "feedforward"

    def uncovered(why: str) -> Check:
        return Check(NAME_UNCOVERED, BOUNDED, None, "whole run",
                     f"shaft-speed time constant {T:g} s: {why}; the lag enters 'V1 along "
                     "trajectory' only as a measured disturbance (max |tau - tau_cmd| / "
                     f"capacity {gap:.3g})", {**detail, "reason": why})

    if not np.all(tc == tc[0]):
        return uncovered("unequal time constants (the certificate is for a common one)")
    if not whole:
        return uncovered("the whole-loop linearization is of the feedforward Kaminer law")
    plant = s_sim.plant
    if plant.model != "nominal" or plant.current.speed > 0:
        return uncovered("the linearization is of the design model without current; this run "
                         f"has the {plant.model} plant and a {plant.current.speed:g} m/s "
                         "current (with a current the path is not an equilibrium)")
    if s_sim.sample_time > 0:
        return uncovered("a sampled-data run: the lag certificate is for the continuous law "
                         "and is not combined with the hold")
    op = lag.operating_thrust(design, ves, law, path.k)
    detail["min_thrust_fraction_on_path"] = op["min_fraction"]
    detail["thrust_on_path"] = op["per_curvature"]
    if op["min_fraction"] <= lag.ZERO_THRUST:
        k, _, i = min(op["per_curvature"], key=lambda e: e[1])
        return uncovered(f"thruster {i + 1} idles on the path at curvature {k:.4g} 1/m "
                         "(f = K |n| n is flat at n = 0: the lag has no linearization "
                         "there)")
    if not op["inside"]:
        return uncovered("the force on the path saturates a thruster")
    X = a.get("lag_X") if float(a.get("lag_time_constant", -1.0)) == T else None
    r = lag.recheck(design, ves, T, law, path.k, X)
    lins = sampled.local_models(design, ves, law, path.k)
    T_loc = scan.first_failure(lambda t: -lag.local_abscissa(lins, t), lag.T_LO,
                               lag.T_HI, lag.RTOL)
    T_vel = float(a.get("lag_T_max_velocity", np.nan))
    if not np.isfinite(T_vel):  # an older design.h5: the solver-free lower bound
        mo = lag.vertex_models(design, ves)
        T_vel = scan.first_failure(
            lambda t: lag.velocity_certificate(mo, t, solver=False)[0], lag.T_LO,
            lag.T_HI, lag.RTOL)
    T_max = min(T_vel, T_loc)
    detail.update(T_lag_max=T_max, T_lag_max_velocity=T_vel, T_lag_max_local=T_loc,
                  T_lag_max_recorded=float(a.get("lag_T_max", np.nan)), **r)
    ok = T <= T_max and r["margin_velocity"] > 0 and r["abscissa_local"] < 0
    what = (f"time constant T = {T:g} s, T_lag_max = {T_max:.4g} s (velocity loop "
            f"{T_vel:.4g} s, whole loop at the path {T_loc:.4g} s); velocity-loop decay "
            f"{r['margin_velocity']:.3g} 1/s, whole-loop spectral abscissa "
            f"{r['abscissa_local']:.3g} 1/s")
    if not ok:
        return Check(NAME, FAIL, float(T_max - T), f"T = {T:g} s > T_lag_max = {T_max:.4g} s"
                     if T > T_max else f"T = {T:g} s", "refused: " + what, detail)
    return Check(NAME, PASS, float(T_max - T), f"T = {T:g} s",
                 what + "; certified locally: exponential stability of the lagged loop near "
                 "the path, and of the unforced velocity-error loop with the lag over the "
                 "design range (the feedforward's own lag enters as a disturbance, measured "
                 "in d) (smallest thrust on the path "
                 f"{op['min_fraction']:.3g} f_max); away from it the run is checked as "
                 "bounded ('V1 along trajectory', lag force error in d)", detail)
