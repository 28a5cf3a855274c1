"""verify trusts no number it can recompute (docs/theory.md sec. 6.11).

A ``sim.h5`` holds the raw state of the closed loop at every sample (``eta``, ``nu``, the
controller's states ``xc``, ``s`` first, and the thrusts when the thrusters lag: their
shaft speeds are the actuator states, ``f = K |n| n``) and many
signals derived from it (errors, ``delta``, ``V1``, ``V1dot``, ``tau_cmd``, ``tau``, ...).
Verification re-derives every derived signal from the raw state with the closed loop the
spec and the design describe (:func:`pfctl.simulate.build_loop`, evaluated vectorized over
the samples by :func:`pfctl.trajectory.record`, the function that recorded them), fails
"recorded signals" where the file disagrees beyond round-off, and certifies from the
recomputed values only. "closed-loop solution" checks that the raw states themselves solve
the closed loop between samples: Simpson's rule on the loop's derivative at the samples
against the states' increments, in the integrator's own error norm (``rtol``, ``atol``).
The file's seal is a checksum only: a file without one is checked the same way.
"""

from __future__ import annotations

import math

import numpy as np

from ..closedloop import IX_F, IX_S
from .checks import FAIL, PASS, Check

SIGNAL_RTOL = 1e-9
"""Recorded and recomputed signals agree to this, relative to the signal's largest
magnitude on the run (round-off of the same arithmetic, batch or single run: 1e-12)."""
SOLUTION_FACTOR = 1e3
"""Allowed defect of a pair of sample intervals, in units of the integrator's error norm
(``atol + rtol |X|``, the scale a step's local error is held to), beyond Simpson's own
error: a step's local error plus the output interpolation's (the method's continuous
extension, :func:`pfctl.ode._dense`): measured at most 1.93 on the shipped runs (rtol
1e-6) and 26 on sweep_mc's truth-plant runs (rtol 1e-8), docs/theory.md sec. 6.11. A 1 m
edit of one position gives ~3e3."""
KINK_FRACTION = 0.05
"""At most this fraction of the intervals may hold a kink of the right-hand side."""


def state_rows(loop, sim: dict) -> tuple[np.ndarray | None, str]:
    """The closed-loop state ``X`` (n, n_states) from the raw recorded signals (the
    direction of a turning current, a plant state, from the spec: ``theta_c(0) + rate t``),
    or ``(None, reason)`` when the file lacks a state the loop has."""
    t = np.asarray(sim["t"], float)
    n = len(t)
    X = np.zeros((n, loop.n_states))
    X[:, 0:3] = np.asarray(sim["eta"], float).reshape(n, 3)
    X[:, 3:6] = np.asarray(sim["nu"], float).reshape(n, 3)
    xc = sim.get("xc")
    nxc = len(loop.ix_xc)
    if xc is not None:  # [s, k0, the others]: the heading branch k0 is not a state of X
        xc = np.asarray(xc, float).reshape(n, -1)
        if xc.shape[1] != nxc + 1:
            return None, (f"/sim/xc has {xc.shape[1]} columns; the controller has "
                          f"{nxc + 1} (s, k0, its states)")
        X[:, loop.ix_xc] = xc[:, [0, *range(2, nxc + 1)]]
    elif nxc == 1:
        X[:, IX_S] = np.asarray(sim["s"], float)
    else:
        return None, "no /sim/xc: the controller's internal states are not recorded"
    turn = loop.ix_turn
    if turn.stop > turn.start:  # a turning current: theta_c(t) = theta_c(0) + rate t
        cur = np.broadcast_to(loop.rows.current, (1, 2))[0]
        X[:, turn.start] = np.arctan2(cur[1], cur[0]) + loop.current_turn * t
    nthr = loop.n_thrust_states
    if nthr:
        f = np.asarray(sim.get("thrust", np.empty((n, 0))), float)
        if f.shape != (n, nthr):
            return None, f"/sim/thrust has shape {f.shape}; the lagged thrusters need {nthr}"
        # the actuator states are the shaft speeds, f = K |n| n
        X[:, IX_F:IX_F + nthr] = loop.vessel.thrusters.shaft_speed(f)
    return X, ""


def checked_states(loop, sim: dict):
    """``(t, X, None)`` for a run whose raw state is complete and whose sample times
    increase, else ``(t, None, the failed "recorded signals" check)`` (:func:`state_rows`
    says what is missing)."""
    name = "recorded signals"
    t = np.asarray(sim["t"], float)
    X, why = state_rows(loop, sim)
    if X is None:
        return t, None, Check(name, FAIL, None, "file", why, {})
    if len(t) == 0:
        return t, None, Check(name, FAIL, None, "t", "no samples", {})
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        return t, None, Check(name, FAIL, None, "t", "sample times do not increase", {})
    return t, X, None


def recompute_signals(loop, sim: dict, replay: dict | None = None
                      ) -> tuple[dict | None, Check]:
    """Every signal of the run re-derived from its raw state, and the check that the file
    holds the same. Returns ``(recomputed, check)``; ``recomputed`` is None when the
    state is incomplete (nothing can be certified from such a file). ``replay``: of a
    sampled run, :func:`replay_sampled` (the held command at each output sample, with
    which the signals are evaluated, and the per-instant signals, compared too)."""
    from ..trajectory import record

    name = "recorded signals"
    t, X, refused = checked_states(loop, sim)
    if refused is not None:
        return None, refused
    loop = loop.started(X[0])  # the heading branch k0 from the first state, not the file
    rec = record(loop, [(t, X)], held=None if replay is None else replay["held"])[0]
    if replay is not None:
        rec.update(replay["samples"])
    worst, where, compared, missing = 0.0, "-", [], []
    per_signal = {}
    for k, v in rec.items():
        if k in ("t", "eta", "nu") or k not in sim:
            if k not in sim:
                missing.append(k)
            continue
        got = np.asarray(sim[k])
        want = np.asarray(v)
        if got.shape != want.shape and got.size == want.size:
            got = got.reshape(want.shape)
        if got.shape != want.shape:
            per_signal[k] = math.inf
            worst, where = math.inf, k
            continue
        compared.append(k)
        if want.dtype == bool or got.dtype == bool:
            e = float(np.count_nonzero(got.astype(bool) != want.astype(bool)))
            j = int(np.argmax(got.astype(bool) != want.astype(bool))) if e else 0
            err = math.inf if e else 0.0
        else:
            want, got = want.astype(float), got.astype(float)
            scale = float(np.max(np.abs(want), initial=0.0)) + 1e-300
            d = np.abs(got - want)
            d = np.where(np.isnan(d) & np.isnan(want) & np.isnan(got), 0.0, d)
            d = np.where(np.isnan(d), np.inf, d)
            err = float(np.max(d, initial=0.0)) / scale
            j = (int(np.unravel_index(np.argmax(d), d.shape)[0]) if d.size else 0)
        per_signal[k] = err
        if err > worst:
            worst, where = err, f"{k} at t={t[min(j, len(t) - 1)]:.2f} s"
    ok = worst <= SIGNAL_RTOL
    detail = {"max_rel_difference": worst, "per_signal": per_signal,
              "not_in_file": missing, "tolerance": SIGNAL_RTOL}
    summary = (f"{len(compared)} signals recomputed from eta, nu, xc"
               + (", thrust" if loop.n_thrust_states else "")
               + f"; largest difference {worst:.2e} of the signal's range"
               + (f" (tolerance {SIGNAL_RTOL:g})" if ok else
                  f" at {where}: the file's derived signals are not those of its states"))
    margin = SIGNAL_RTOL - worst if math.isfinite(worst) else None
    return dict(rec, t=t), Check(name, PASS if ok else FAIL, margin, where, summary, detail)


def check_start(spec, sim: dict) -> Check:
    """The run starts where its spec says: ``eta(0), nu(0)`` of the file equal
    ``simulation.initial`` (the integrator's first sample is the initial state itself, so
    to round-off of the degree-to-radian conversion). A trajectory that solves the loop
    from another start (a file of another spec, or one simulated from a crafted stored
    spec) is not this spec's run."""
    name = "run start"
    i0 = spec.simulation.initial
    want = np.array([i0.x, i0.y, i0.psi, i0.u, i0.v, i0.r], float)
    eta, nu = np.asarray(sim["eta"], float), np.asarray(sim["nu"], float)
    if eta.ndim != 2 or nu.ndim != 2 or not len(eta) or not len(nu):
        return Check(name, FAIL, None, "file", "no first sample of eta, nu", {})
    got = np.concatenate([eta[0], nu[0]])
    diff = np.abs(got - want)
    tol = 1e-12 * np.maximum(1.0, np.abs(want))
    j = int(np.argmax(diff / tol))
    ok = bool(np.all(diff <= tol))
    names = ("x", "y", "psi", "u", "v", "r")
    summary = ("eta(0), nu(0) are simulation.initial" if ok else
               f"the run starts at {names[j]} = {got[j]:.6g}, the spec at {want[j]:.6g}: "
               "not this spec's run")
    return Check(name, PASS if ok else FAIL, float(1.0 - diff[j] / tol[j]) if ok else None,
                 "t=0" if ok else f"{names[j]}(0)", summary,
                 {"max_difference": float(diff.max())})


def y1_crossings(t, y1, y1_dot) -> np.ndarray:
    """True for the sample intervals (n - 1) on which ``y1`` may pass through zero although
    both ends have the same sign: the cubic Hermite interpolant of the samples and their
    exact rates ``y1_dot`` (the run's own, :func:`y1_rate`) has a sign change on the
    interval, or touches zero there. A run that approaches the path can cross it twice
    between two 2 Hz samples (sweep_mc, 1 in ~3e4 runs: ``y1`` from -4.5e-5 m at 214.0 s
    through +5.3e-5 m back to -4.3e-4 m at 214.5 s); the end signs alone miss that kink.
    The interpolant's error is fourth order in the step; its extrema are the roots of its
    derivative (a quadratic), so the test is exact for the cubic."""
    t, y, m = (np.asarray(a, float) for a in (t, y1, y1_dot))
    h = np.diff(t)
    y0, y1e, m0, m1 = y[:-1], y[1:], m[:-1] * h, m[1:] * h
    # p(x) = a x^3 + b x^2 + c x + d on x in [0, 1] (Hermite basis in power form)
    a = 2 * y0 + m0 - 2 * y1e + m1
    b = -3 * y0 - 2 * m0 + 3 * y1e - m1
    c, d = m0, y0
    lo, hi = np.minimum(y0, y1e), np.maximum(y0, y1e)
    # roots of p'(x) = 3a x^2 + 2b x + c
    qa, qb = 3 * a, 2 * b
    with np.errstate(all="ignore"):
        disc = qb * qb - 4 * qa * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        lin = np.abs(qa) <= 1e-12 * (np.abs(qb) + np.abs(c) + 1e-300)
        roots = (np.where(lin, -c / qb, (-qb - sq) / (2 * qa)),
                 np.where(lin, np.nan, (-qb + sq) / (2 * qa)))
        for x in roots:
            ok = (disc >= 0) & np.isfinite(x) & (x > 0) & (x < 1)
            px = ((a * x + b) * x + c) * x + d
            lo = np.where(ok, np.minimum(lo, px), lo)
            hi = np.where(ok, np.maximum(hi, px), hi)
    return (lo <= 0.0) & (hi >= 0.0)


def y1_rate(rec: dict, F: np.ndarray, ix_s: int) -> np.ndarray:
    """The exact ``y1_dot = -kappa s_dot s1 - sin(psi_c) x_dot + cos(psi_c) y_dot`` [m/s]
    at the samples, from the loop's derivative ``F`` (rows of states: ``eta_dot`` first,
    the applied ``s_dot`` at column ``ix_s``) and the recorded errors, path heading and
    curvature (:meth:`pfctl.closedloop.ClosedLoop.error_rates`' second row)."""
    e = np.asarray(rec["errors"], float)
    psi_c, kappa = np.asarray(rec["path_heading"], float), np.asarray(rec["kappa"], float)
    return (-kappa * F[:, ix_s] * e[:, 0] - np.sin(psi_c) * F[:, 0]
            + np.cos(psi_c) * F[:, 1])


def kinks(rec: dict, curvature_jumps: np.ndarray, path=None, f_max=None,
          lagged: bool = False, y1_dot=None, y1_floor: float = 0.0) -> np.ndarray:
    """True for the sample intervals (n - 1) over which the right-hand side is not smooth:
    ``y1`` changes sign (``delta`` has ``|y1|`` in it; with ``y1_dot`` [m/s] at the
    samples, also a double crossing between two samples of one sign,
    :func:`y1_crossings`; not where ``|y1|`` and ``h |y1_dot|`` stay at or below
    ``y1_floor`` [m] on the interval), a thruster reaches or leaves its
    limit (any thruster: the box-constrained allocation changes its active set while the
    run stays saturated; ``f_max`` [N], else the ``saturated`` flag only) or, when the
    thrusters lag (``lagged``), its commanded thrust changes sign (the commanded shaft
    speed has a square root), the path
    curvature jumps, or the target is stopped at an end of an open path."""
    y1 = np.asarray(rec["errors"])[:, 1]
    sat = np.asarray(rec["saturated"], bool)
    cross = np.sign(y1[1:]) != np.sign(y1[:-1])
    if y1_dot is not None:
        cross |= y1_crossings(rec["t"], y1, y1_dot)
    if y1_floor > 0:
        # a crossing of y1 at noise level is no kink worth a window: the jump of nu_dot
        # there is proportional to y1_dot^2 (delta'' jumps, delta_ddot = delta'' y1_dot^2
        # + delta' y1_ddot), negligible where y1 and its motion over the interval are
        # below y1_floor [m]; each flagged interval would open a window of the solution
        # check (a 1 m edit passes in it)
        size = np.maximum(np.abs(y1[1:]), np.abs(y1[:-1]))
        if y1_dot is not None:
            yd = np.abs(np.asarray(y1_dot, float))
            size = np.maximum(size, np.diff(np.asarray(rec["t"], float))
                              * np.maximum(yd[1:], yd[:-1]))
        cross &= ~(size <= y1_floor)
    out = cross | (sat[1:] != sat[:-1])
    f_cmd = rec.get("thrust_cmd")
    if f_max is not None and f_cmd is not None and np.size(f_cmd):
        f_cmd = np.asarray(f_cmd, float)
        at = np.abs(f_cmd) >= np.asarray(f_max, float) * (1 - 1e-6)
        out |= np.any(at[1:] != at[:-1], axis=1)
        # a lagged thruster's commanded shaft speed sign(f) sqrt(|f|/K) is not smooth
        # where its thrust changes sign
        if lagged:
            out |= np.any(np.sign(f_cmd[1:]) != np.sign(f_cmd[:-1]), axis=1)
    out |= curvature_jumps[:-1]
    if path is not None and not path.closed:
        s = np.asarray(rec["s"], float)
        end = (s <= 1e-9) | (s >= path.length - 1e-9)
        out |= end[1:] | end[:-1]
    return out


def simpson_defect(t, X, F):
    """Per pair of intervals ``[t_k-1, t_k+1]`` (k = 1 .. n-2): ``X_k+1 - X_k-1`` minus
    Simpson's rule on the derivative ``F`` at the three samples (unequal steps allowed),
    and Simpson's own truncation error, estimated from the fourth difference of ``F``:
    ``H/90 |d4 F|`` (``H`` the pair's length; the rule errs by ``(H/2)^5/90 |F^(4)|`` and
    ``d4 F ~ (H/2)^4 F^(4)``), the largest over the neighbouring pairs. (n-2, n_states)."""
    h0, h1 = (t[1:-1] - t[:-2])[:, None], (t[2:] - t[1:-1])[:, None]
    H = h0 + h1
    integral = H / 6.0 * ((2.0 - h1 / h0) * F[:-2] + H**2 / (h0 * h1) * F[1:-1]
                          + (2.0 - h0 / h1) * F[2:])
    r = X[2:] - X[:-2] - integral
    n = len(t)
    d4 = np.zeros_like(X)
    if n >= 5:
        d4[2:-2] = np.abs(F[:-4] - 4 * F[1:-3] + 6 * F[2:-2] - 4 * F[3:-1] + F[4:])
        d4[:2], d4[-2:] = d4[2], d4[-3]
    else:
        d4[:] = np.abs(np.diff(F, axis=0)).max(axis=0, initial=0.0)
    d4 = np.maximum(np.maximum(d4[:-2], d4[1:-1]), d4[2:])
    return r, H / 90.0 * d4


def check_solution(loop, t, X, rtol: float, atol: float, kink: np.ndarray,
                   window: float = 0.0, F=None) -> Check:
    """The recorded states solve the closed loop between samples (docs/theory.md sec.
    6.11): over every pair of intervals, ``X_k+1 - X_k-1`` against Simpson's rule on the
    loop's derivative ``F(X)`` at the three samples (one evaluation of the loop per
    sample), in the integrator's error norm ``|.| / (atol + rtol max |X|)``, beyond
    Simpson's own truncation error (:func:`simpson_defect`); at most
    :data:`SOLUTION_FACTOR`. Within ``window`` [s] of a kink of the right-hand side
    (``kink``, per interval; the window covers the integrator step across it, whose
    samples are interpolated across the kink) twice the derivative's largest jump at a
    kink times the longer of the pair's length and the window,
    ``2 max(H, window) max |F_j+1 - F_j|``, plus ``2 max(H, window)^2`` times the largest
    jump of ``nu_dot`` (for the states it integrates into), is allowed on top; at most
    :data:`KINK_FRACTION` of the intervals may hold a kink. ``F``: the loop's derivative
    at ``X`` if the caller has it (``loop.rhs(X)``)."""
    name = "closed-loop solution"
    t = np.asarray(t, float)
    if len(t) < 3:
        return Check(name, FAIL, None, "-", f"too few samples ({len(t)}) to check", {})
    with np.errstate(all="ignore"):
        if F is None:
            F = loop.rhs(X)
        r, trunc = simpson_defect(t, X, F)
    H = (t[2:] - t[:-2])[:, None]
    scale = atol + rtol * np.maximum(np.maximum(np.abs(X[:-2]), np.abs(X[1:-1])),
                                     np.abs(X[2:]))
    excess = np.maximum(np.abs(r) - trunc, 0.0)
    err = np.max(excess / scale, axis=1)
    n_kink = int(kink.sum())
    near = kink.copy()
    if window > 0 and n_kink:
        tk = t[:-1][kink]
        lo = np.searchsorted(tk, t[:-1] - window, side="left")
        hi = np.searchsorted(tk, t[1:] + window, side="right")
        near |= hi > lo
    pair_kink = near[:-1] | near[1:]  # pair k spans intervals k-1 and k
    dF = np.abs(np.diff(F, axis=0))
    # The step across a kink and its interpolated samples follow neither side's
    # derivative: each pair in its window may be off by up to twice the kink's jump (the
    # largest on the run, per state) times the longer of the pair and the window (the
    # step's length, which the window estimates).
    # The states whose derivative is continuous there (positions, s) inherit the jump of
    # the accelerations one order later: (length)^2 times the largest jump of nu_dot.
    J = dF[kink].max(axis=0) if n_kink else np.zeros(X.shape[1])
    L = np.maximum(H, window)
    jump = np.maximum(H * np.maximum(dF[:-1], dF[1:]),
                      2.0 * L * J + 2.0 * L**2 * float(J[3:6].max(initial=0.0)))
    err_k = np.max(np.maximum(excess - jump, 0.0) / scale, axis=1)
    err = np.where(pair_kink, err_k, err)
    err = np.where(np.isnan(err), np.inf, err)
    ratio = err / SOLUTION_FACTOR
    j = int(np.argmax(ratio))
    too_many = n_kink > max(2, KINK_FRACTION * (len(t) - 1))
    ok = bool(ratio[j] <= 1.0) and not too_many
    smooth = err[~pair_kink]
    detail = {"max_defect_smooth": float(smooth.max()) if smooth.size else 0.0,
              "max_defect_at_kinks": float(err[pair_kink].max()) if pair_kink.any() else 0.0,
              "kink_intervals": n_kink, "near_kink_pairs": int(pair_kink.sum()),
              "kink_window": window, "rtol": rtol, "atol": atol, "limit": SOLUTION_FACTOR}
    where = f"t={t[j]:.2f}..{t[j + 2]:.2f} s"
    if too_many:
        summary = (f"{n_kink} of {len(t) - 1} intervals at kinks of the right-hand side "
                   f"(more than {KINK_FRACTION:.0%}): the run is not checkable as smooth")
    else:
        summary = (f"largest defect {detail['max_defect_smooth']:.3g} x (atol + rtol |X|) "
                   f"beyond Simpson's error over {len(t) - 2} interval pairs, "
                   f"{detail['max_defect_at_kinks']:.3g} beyond the derivative's jump near "
                   f"{n_kink} kinks (limit {SOLUTION_FACTOR:g})"
                   + ("" if ok else ": the states do not solve the loop"))
    margin = float(1.0 - ratio[j]) if math.isfinite(ratio[j]) else None
    return Check(name, PASS if ok else FAIL, margin, where, summary, detail)


REPLAY_TIGHTEN = 1e-2
"""The replay of a sampled run integrates with the run's tolerances times this."""


def replay_sampled(loop, t, X, T: float, delay: float, rtol: float, atol: float) -> dict:
    """The held command of a sampled run (docs/theory.md sec. 10, 6.11) recomputed from
    its recorded states, and the defect of those states, by replaying the hybrid loop of
    :func:`pfctl.simulate.integrate_sampled` between output samples.

    From each output sample's recorded state the loop is integrated (DOPRI5 on
    :meth:`pfctl.closedloop.ClosedLoop.held_rhs`, tolerances times
    :data:`REPLAY_TIGHTEN`) to the next one; at every sample instant ``t_k = k T`` met on
    the way the controller's command is recomputed with the law from the state there
    (the recorded state when ``t_k`` is an output sample, else the replayed one):
    nothing of ``/sim/tau_held`` is trusted. ``tau`` is applied after the delay
    ``d = m T + f`` (FIFO), the target speed is held over ``[t_k, t_k+1)``. Returns
    ``held`` (``tau_cmd`` (n, 3), ``s_dot`` (n,), ``xi_dot`` or None: the command
    acting at each output sample), ``defect`` (n - 1, n_states: replayed minus recorded
    state at samples 1..n-1) and the per-instant signals ``t_samples``, ``tau_held``
    (the allocated force), ``V1_samples``, ``y1_samples``."""
    from ..design.sampled import split_delay
    from ..ode import dopri5

    t, X = np.asarray(t, float), np.asarray(X, float)
    n = len(t)
    m, frac = split_delay(T, delay)
    t_last = float(t[-1])
    K = int(np.floor(t_last / T + 1e-9)) + 1
    rt, at = rtol * REPLAY_TIGHTEN, atol * REPLAY_TIGHTEN
    defect = np.zeros((max(n - 1, 0), X.shape[1]))
    held: list = [None] * n
    cmds: list = []
    Xk: list = []
    state = {"x": X[0].copy(), "t": 0.0, "i": 1}

    def go(fun, tb):  # integrate the replayed state to tb
        if tb > state["t"]:
            sol = dopri5(fun, (state["t"], tb), state["x"], np.array([tb]), rtol=rt, atol=at)
            state["x"] = (sol.y[-1].copy() if sol.t.size else
                          np.full_like(state["x"], np.nan))
        state["t"] = tb

    def restart(i):  # output sample i reached: its defect, then on from the record
        defect[i - 1] = state["x"] - X[i]
        state["x"], state["t"], state["i"] = X[i].copy(), float(t[i]), i + 1

    with np.errstate(all="ignore"):
        for k in range(K):
            tk = k * T
            i = state["i"]
            at_sample = i < n and abs(t[i] - tk) <= 1e-9 * max(1.0, tk)
            if at_sample:
                restart(i)
            elif k == 0:
                at_sample, i = True, 0
            x = state["x"]
            Xk.append(x.copy())
            cmd = loop.sample(x)
            cmds.append(cmd)
            late, now = cmds[max(k - m - 1, 0)], cmds[max(k - m, 0)]
            t_next = min((k + 1) * T, t_last) if k + 1 < K else t_last
            t_f = min(tk + frac, t_next)
            pieces = ([(t_f, late)] if frac > 0 else []) + [(t_next, now)]
            pieces = [(tb, c) for tb, c in pieces if tb > tk] if t_next > tk else []
            if at_sample:
                held[i] = ((pieces[0][1] if pieces else now), cmd)
            ta = tk
            for tb, c in pieces:
                fun = loop.held_rhs(c.tau_cmd, cmd.s_dot, cmd.xi_dot)
                last = tb >= t_last - 1e-12
                while state["i"] < n and (t[state["i"]] < tb - 1e-12 or last):
                    j = state["i"]
                    go(fun, float(t[j]))
                    restart(j)
                    held[j] = (c, cmd)
                go(fun, tb)
                ta = tb
            del ta
    Xk_a = np.asarray(Xk, float)
    sig = loop.evaluate(Xk_a)
    tau_cmd_k = np.asarray([c.tau_cmd for c in cmds], float).reshape(-1, 3)
    f_cmd, _, tau_k = loop.actuate(tau_cmd_k, np.zeros((len(cmds), loop.n_states)))
    if f_cmd is not None:
        tau_k = f_cmd @ loop.allocator.thrusters.T.T
    V1k = (loop.controller.V1(sig["s1"], sig["y1"], sig["psi_f"], sig["z"])
           if loop.baseline is None else np.full(len(cmds), np.nan))
    xi = (np.array([h[1].xi_dot for h in held]).reshape(n, -1)
          if loop.baseline is not None else None)
    rows = (np.array([h[0].tau_cmd for h in held], float).reshape(n, 3),
            np.array([h[1].s_dot for h in held], float), xi)
    return {"held": rows, "defect": defect,
            "samples": {"t_samples": np.arange(K) * T, "tau_held": tau_k,
                        "V1_samples": np.asarray(V1k, float),
                        "y1_samples": np.asarray(sig["y1"], float)}}


def check_replay(t, X, defect, rtol: float, atol: float) -> Check:
    """"closed-loop solution" of a sampled run: the recorded states against the replay
    of :func:`replay_sampled` from the previous output sample, in the integrator's
    error norm ``|.| / (atol + rtol max |X|)``; at most :data:`SOLUTION_FACTOR` (the
    run's global error over one output interval, a few steps' local errors, plus the
    replay's, 100 times smaller). No Simpson stencil crosses a hold piece: the replay
    integrates each piece with its own held command."""
    name = "closed-loop solution"
    t, X = np.asarray(t, float), np.asarray(X, float)
    if len(t) < 2:
        return Check(name, FAIL, None, "-", f"too few samples ({len(t)}) to check", {})
    scale = atol + rtol * np.maximum(np.abs(X[:-1]), np.abs(X[1:]))
    err = np.max(np.abs(defect) / scale, axis=1)
    err = np.where(np.isnan(err), np.inf, err)
    ratio = err / SOLUTION_FACTOR
    j = int(np.argmax(ratio))
    ok = bool(ratio[j] <= 1.0)
    detail = {"max_defect_replay": float(err[j]), "intervals": len(t) - 1,
              "rtol": rtol, "atol": atol, "limit": SOLUTION_FACTOR,
              "method": "replay of the sampled loop between output samples"}
    summary = (f"sampled run replayed from each of {len(t) - 1} output samples with the "
               f"held command recomputed at every sample instant: largest defect "
               f"{err[j]:.3g} x (atol + rtol |X|) (limit {SOLUTION_FACTOR:g})"
               + ("" if ok else ": the states do not solve the sampled loop"))
    margin = float(1.0 - ratio[j]) if math.isfinite(ratio[j]) else None
    return Check(name, PASS if ok else FAIL, margin, f"t={t[j]:.2f}..{t[j + 1]:.2f} s",
                 summary, detail)
