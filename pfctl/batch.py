"""Many closed loops at once: a vectorized right-hand side and a batched Dormand-Prince.

Scenarios that share a design, a controller and the integration settings, and differ in
their initial state and plant (truth-model scale errors, current), are integrated together:
every array carries a leading scenario axis ``(n_scen, ...)``. The integrator is the
Dormand-Prince 5(4) scheme of :func:`pfctl.ode.dopri5` (tableau, initial step, error norm,
step-size control, retreat on non-finite states, Hermite sampling, terminal events by
bisection), applied to each scenario with its own time and step; rows that are done are
masked out. Each scenario's result therefore follows the one-at-a-time
:func:`pfctl.simulate.simulate` to round-off (same number of steps), with the cost of
each numpy call spread over all scenarios.

The guidance and control laws (:class:`pfctl.control.Controller`,
:class:`pfctl.baseline.BaselineController`) are vectorized already; here are the plant
(nominal and truth, incl. a vectorized 3-DOF Coriolis), the actuators (the allocator's
pseudo-inverse for all rows, its exact BVLS solution only for rows out of limits), the
kinematics, the events and the recording of every signal. Specs whose method is not
Dormand-Prince 5(4) (``LSODA`` for the paper law, or ``Radau``/``BDF``/``DOP853`` set in
the spec) run one at a time through :func:`pfctl.simulate.simulate`. No I/O.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import numpy as np

from . import ode, vessel as vessel_mod
from .closedloop import IX_F, IX_S, ClosedLoop
from .simulate import (EVENT_NAMES, SIGNALS, Trajectory, build_loop, event_outcome,
                       pick_method, simulate)
from .spec import Spec

# Dormand-Prince 5(4): the tableau of pfctl.ode
RK_A = [np.array(a, float) for a in ode._A]
RK_B = np.asarray(ode._B, float)
RK_E = np.asarray(ode._E, float)
MAX_STEPS = 1_000_000
"""Accepted steps after which a scenario is reported as failed (as :func:`pfctl.ode.dopri5`)."""

BATCHED_METHODS = ("DOPRI5", "RK45")
"""Methods integrated in batches (by the scheme of :func:`pfctl.ode.dopri5`: exact for
DOPRI5, within the tolerances for scipy's RK45); others run one at a time."""


# status codes of a row of the integrator
RUNNING, DONE, EVENT, FAILED = 0, 1, 2, 3


# --------------------------------------------------------------------------- plant
def coriolis(nu, m, mxg, a11, a22, a23):
    """``(C_RB(nu) + C_A(nu)) nu`` for 3-DOF (Fossen 2011, eqs. 6.43, 6.51), vectorized.

    ``nu`` (..., 3) [m/s, m/s, rad/s]; ``m`` [kg], ``mxg`` [kg m] and the added-mass
    entries ``a11, a22`` [kg], ``a23`` [kg m] broadcast against ``nu[..., 0]``.
    Returns (..., 3) [N, N, N m]; equals :meth:`pfctl.vessel.TruthPlant.coriolis` row by row.
    """
    u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
    w = a22 * v + a23 * r
    crb = (-m * v * r - mxg * r * r, m * u * r, mxg * u * r)
    ca = (-w * r, a11 * u * r, w * u - a11 * u * v)
    return np.stack([crb[0] + ca[0], crb[1] + ca[1], crb[2] + ca[2]], axis=-1)


def _mv(A, x):
    """``A @ x`` over leading axes: A (..., 3, 3) or (3, 3), x (..., 3)."""
    return np.einsum("...ij,...j->...i", A, x)


@dataclass(frozen=True)
class BatchLoop:
    """The closed loops of ``n`` scenarios: one shared :class:`ClosedLoop` (controller,
    path, vessel, actuators) and per-scenario plant arrays with a leading scenario axis."""

    base: ClosedLoop
    current: np.ndarray
    """(n, 2) current velocity in NED [m/s]."""
    truth: dict | None = None
    """None (nominal plant) or arrays ``Minv, D`` (n, 3, 3) and ``m, mxg, a11, a22, a23``
    (n,) of each scenario's truth plant."""

    @classmethod
    def from_specs(cls, specs: list[Spec], design) -> "BatchLoop":
        """Loops of compatible specs (same :func:`batch_key`)."""
        base = build_loop(specs[0], design)
        cur = np.zeros((len(specs), 2))
        for i, s in enumerate(specs):  # as pfctl.simulate.build_loop
            c = s.simulation.plant.current
            cur[i] = c.speed * np.array([np.cos(c.direction), np.sin(c.direction)])
        truth = None
        if specs[0].simulation.plant.model == "truth":
            plants = [vessel_mod.truth_plant(base.vessel, s.simulation.plant.M_scale,
                                             s.simulation.plant.D_scale, c,
                                             q=s.simulation.plant.q)
                      for s, c in zip(specs, cur)]
            truth = dict(Minv=np.stack([p.Minv for p in plants]),
                         D=np.stack([p.D for p in plants]),
                         m=np.array([p.M_RB[0, 0] for p in plants]),
                         mxg=np.array([p.M_RB[1, 2] for p in plants]),
                         a11=np.array([p.M_A[0, 0] for p in plants]),
                         a22=np.array([p.M_A[1, 1] for p in plants]),
                         a23=np.array([p.M_A[1, 2] for p in plants]))
        return cls(base, cur, truth)

    @classmethod
    def from_loop(cls, loop: ClosedLoop) -> "BatchLoop":
        """The batch of one: ``loop`` itself, with its plant as arrays of one row."""
        truth = None
        if loop.truth is not None:
            p = loop.truth
            truth = dict(Minv=p.Minv[None], D=p.D[None], m=np.array([p.M_RB[0, 0]]),
                         mxg=np.array([p.M_RB[1, 2]]), a11=np.array([p.M_A[0, 0]]),
                         a22=np.array([p.M_A[1, 1]]), a23=np.array([p.M_A[1, 2]]))
        return cls(loop, np.asarray(loop.current, float)[None], truth)

    @property
    def n(self) -> int:
        return self.current.shape[0]

    def take(self, rows) -> "BatchLoop":
        """The loops of the scenarios ``rows`` (an index array; repeats allowed)."""
        truth = None if self.truth is None else {k: v[rows] for k, v in self.truth.items()}
        return BatchLoop(self.base, self.current[rows], truth)

    # ---- right-hand side -----------------------------------------------------------
    def allocate(self, tau_cmd):
        """Thrusts (k, n_thr) for ``tau_cmd`` (k, 3): the allocator's pseudo-inverse for
        every row, its exact box-constrained solution only for rows out of limits."""
        al = self.base.allocator
        f = tau_cmd @ al.T_pinv.T
        fmax = al.thrusters.f_max
        bad = np.flatnonzero(np.any(np.abs(f) > fmax, axis=-1)
                             & np.all(np.isfinite(tau_cmd), axis=-1))
        for i in bad:
            f[i] = al.allocate(tau_cmd[i])
        return f

    def evaluate(self, X) -> dict:
        """Every signal of the loops at states ``X`` (k, n_states), one row per scenario
        of this loop (same names as :meth:`ClosedLoop.evaluate`, with a leading axis)."""
        b = self.base
        eta, nu, s = X[:, 0:3], X[:, 3:6], X[:, IX_S]
        c, sn = np.cos(eta[:, 2]), np.sin(eta[:, 2])
        eta_dot = np.stack([c * nu[:, 0] - sn * nu[:, 1] + self.current[:, 0],
                            sn * nu[:, 0] + c * nu[:, 1] + self.current[:, 1], nu[:, 2]],
                           axis=-1)
        if b.baseline is None:
            sig = b.controller.command(eta, nu, s, b.path)
        else:
            sig = b.baseline.command(eta, nu, s, X[:, b.ix_xi], b.path, eta_dot[:, :2])
        tau_cmd = sig["tau_cmd"]
        nthr = b.n_thrust_states
        f_cmd = self.allocate(tau_cmd) if b.allocator is not None else None
        f = X[:, IX_F:IX_F + nthr] if nthr else f_cmd
        if b.allocator is not None:
            tau = f @ b.allocator.thrusters.T.T
        elif b.limit:
            tau = np.clip(tau_cmd, -b.vessel.tau_max, b.vessel.tau_max)
        else:
            tau = tau_cmd
        if self.truth is None:
            ves = b.vessel
            nu_dot = _mv(ves.Minv, tau - _mv(ves.D(nu[:, 0]), nu))
        else:
            tr = self.truth
            cor = coriolis(nu, tr["m"], tr["mxg"], tr["a11"], tr["a22"], tr["a23"])
            nu_dot = _mv(tr["Minv"], tau - cor - _mv(tr["D"], nu))
        sd = sig["s_dot"]
        if not b.path.closed:
            L = b.path.length
            sd = np.where(((s >= L) & (sd > 0)) | ((s <= 0) & (sd < 0)), 0.0, sd)
        sig.update(tau=tau, f_cmd=f_cmd, f=f, nu_dot=nu_dot, eta_dot=eta_dot,
                   s_dot_applied=sd)
        return sig

    def rhs(self, X):
        sig = self.evaluate(X)
        b = self.base
        dX = np.empty_like(X)
        dX[:, 0:3] = sig["eta_dot"]
        dX[:, 3:6] = sig["nu_dot"]
        dX[:, IX_S] = sig["s_dot_applied"]
        n = b.n_thrust_states
        if n:
            tc = np.maximum(b.time_constant, 1e-9)
            dX[:, IX_F:IX_F + n] = (sig["f_cmd"] - X[:, IX_F:IX_F + n]) / tc
        if b.baseline is not None:
            dX[:, b.ix_xi] = sig["xi_dot"]
        return dX

    def V1_and_rate(self, sig):
        """``(V1, V1dot)`` along the actual motion (NaN for the baseline)."""
        b = self.base
        if b.baseline is not None:
            nan = np.full(np.shape(sig["y1"]), np.nan)
            return nan, nan.copy()
        psi_c, kappa, s_dot = sig["psi_c"], sig["kappa"], sig["s_dot_applied"]
        c, sn = np.cos(psi_c), np.sin(psi_c)
        vx, vy = sig["eta_dot"][:, 0], sig["eta_dot"][:, 1]
        s1, y1 = sig["s1"], sig["y1"]
        x_dot = (-s_dot * (1 - kappa * y1) + c * vx + sn * vy,
                 -kappa * s_dot * s1 - sn * vx + c * vy,
                 sig["eta_dot"][:, 2] - kappa * s_dot)
        ctrl = b.controller
        V1 = ctrl.V1(s1, y1, sig["psi_f"], sig["z"])
        return V1, ctrl.V1_rate(sig, x_dot, sig["nu_dot"], s_dot)

    # ---- events (those of pfctl.simulate, one column each) -------------------------
    def events(self, X, spec: Spec) -> np.ndarray:
        """Event function values (k, n_events); a terminal event fires where a column
        crosses zero downwards."""
        from .guidance import path_errors

        b, sim = self.base, spec.simulation
        _, y1, *_ = path_errors(X[:, :3], X[:, IX_S], b.path)
        cols = [sim.max_cross_track - np.abs(y1),
                sim.max_speed - np.max(np.abs(X[:, 3:6] * [1, 1, b.vessel.length]), axis=-1),
                np.where(np.all(np.isfinite(X), axis=-1), 1.0, -1.0)]
        if not b.path.closed:
            cols.append(b.path.length - X[:, IX_S] - 1e-6)
        return np.stack(cols, axis=-1)


# --------------------------------------------------------------------------- integrator
def _norm(x):
    """RMS over the last axis (the error norm of :mod:`pfctl.ode`)."""
    return np.sqrt(np.mean(x * x, axis=-1))


def _hermite(t0, y0, f0, t1, y1, f1, t):
    """Cubic Hermite interpolant of each row's step (as :func:`pfctl.ode._hermite`);
    ``t0, t1, t`` (k,), states (k, n)."""
    h = (t1 - t0)[:, None]
    s = ((t - t0) / (t1 - t0))[:, None]
    h00 = (1 + 2 * s) * (1 - s) ** 2
    h10 = s * (1 - s) ** 2
    h01 = s * s * (3 - 2 * s)
    h11 = s * s * (s - 1)
    return h00 * y0 + h * h10 * f0 + h01 * y1 + h * h11 * f1


def integrate_batch(loop: BatchLoop, X0: np.ndarray, spec: Spec) -> list[tuple]:
    """Integrate every scenario of ``loop`` from ``X0`` (n, n_states) as
    :func:`pfctl.ode.dopri5` integrates one: same tableau, initial step, error norm,
    step-size control, non-finite retreat, events (bisection on the cubic Hermite
    interpolant) and output sampling, each row with its own time and step; ``spec`` is
    any of the batch (they share tolerances, output times and limits).

    Returns one ``(t, X, status, message, stats)`` per scenario, like
    :func:`pfctl.simulate.integrate`.
    """
    sim = spec.simulation
    rtol, atol = sim.rtol, sim.atol
    n_out = int(np.floor(sim.t_final * sim.output_rate + 1e-9)) + 1
    t_eval = np.linspace(0.0, (n_out - 1) / sim.output_rate, n_out)
    tf = float(t_eval[-1])
    N, n = X0.shape
    wall0 = time.perf_counter()

    Y = np.full((N, n_out, n), np.nan)
    y = np.array(X0, float)
    k_out = np.zeros(N, int)
    while k_out[0] < n_out and t_eval[k_out[0]] <= 0.0:
        Y[:, k_out[0]] = y
        k_out += 1
    t = np.zeros(N)
    status = np.full(N, RUNNING)
    which = np.full(N, -1)
    t_hit = np.zeros(N)
    nsteps = np.zeros(N, int)
    nfev = np.zeros(N, int)
    fail_msg: dict[int, str] = {}

    with np.errstate(all="ignore"):
        f = loop.rhs(y)
        nfev += 1
        g_prev = loop.events(y, spec)
        scale = atol + np.abs(y) * rtol
        d0, d1 = _norm(y / scale), _norm(f / scale)
        h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / d1)
        f1 = loop.rhs(y + h0[:, None] * f)
        nfev += 1
        d2 = _norm((f1 - f) / scale) / h0
        dm = np.maximum(d1, d2)
        h1 = np.where(dm <= 1e-15, np.maximum(1e-6, h0 * 1e-3), (0.01 / dm) ** 0.2)
        h = np.minimum(100 * h0, h1)

        status[t >= tf] = DONE
        active = np.flatnonzero(status == RUNNING)
        sub, sub_rows = None, None
        K = np.empty((7, N, n))
        while active.size:
            # per-row guards of pfctl.ode.dopri5, in its order
            ta = t[active]
            over = nsteps[active] >= MAX_STEPS
            ha = np.minimum(h[active], tf - ta)
            small = ~over & (ha < 1e-12 * np.maximum(1.0, np.abs(ta)))
            for j in np.flatnonzero(over | small):
                i = active[j]
                status[i] = FAILED
                fail_msg[i] = (f"too many steps ({MAX_STEPS})" if over[j] else
                               f"step size underflow at t = {t[i]:.6g}")
            if (over | small).any():
                keep = ~(over | small)
                active, ta, ha = active[keep], ta[keep], ha[keep]
                if not active.size:
                    break
            if sub_rows is None or sub_rows.size != active.size or np.any(sub_rows != active):
                sub, sub_rows = loop.take(active), active.copy()
            ya, fa = y[active], f[active]
            k = active.size
            Ka = K[:, :k]
            Ka[0] = fa
            hc = ha[:, None]
            for st in range(1, 6):
                yi = ya + hc * np.einsum("s,skn->kn", RK_A[st], Ka[:st])
                Ka[st] = sub.rhs(yi)
            y_new = ya + hc * np.einsum("s,skn->kn", RK_B, Ka[:6])
            f_new = sub.rhs(y_new)
            Ka[6] = f_new
            nfev[active] += 6
            finite = np.all(np.isfinite(y_new), axis=1) & np.all(np.isfinite(f_new), axis=1)
            err = hc * np.einsum("s,skn->kn", RK_E, Ka)
            scale = atol + rtol * np.maximum(np.abs(ya), np.abs(y_new))
            en = _norm(err / scale)
            # non-finite: retreat by 4 (fail below 1e-9 s); too large an error: shrink
            bad = ~finite
            h_bad = ha * 0.25
            for j in np.flatnonzero(bad & (h_bad < 1e-9)):
                i = active[j]
                status[i] = FAILED
                fail_msg[i] = f"non-finite state at t = {t[i]:.6g}"
            rej = finite & (en > 1.0)
            h_rej = ha * np.maximum(0.2, 0.9 * en ** -0.2)
            acc = finite & ~rej
            h[active] = np.where(bad, h_bad, np.where(rej, h_rej, ha))

            ja = np.flatnonzero(acc)
            if ja.size:
                rows = active[ja]
                t_old, y_old, f_old = ta[ja], ya[ja], fa[ja]
                hn, yn, fn, enj = ha[ja], y_new[ja], f_new[ja], en[ja]
                tn = t_old + hn
                nsteps[rows] += 1
                # terminal events: g from >= 0 to < 0, located on the interpolant
                g_new = sub.take(ja).events(yn, spec)
                hit = (g_prev[rows] >= 0) & (g_new < 0)
                t_stop = tn.copy()
                ev = np.flatnonzero(hit.any(axis=1))
                if ev.size:
                    roots = np.full(hit.shape, np.inf)
                    for e in range(hit.shape[1]):
                        rr = ev[hit[ev, e]]
                        if rr.size:
                            roots[rr, e] = _event_root(
                                sub.take(ja[rr]), spec, e, t_old[rr], y_old[rr],
                                f_old[rr], tn[rr], yn[rr], fn[rr])
                    first = np.argmin(roots[ev], axis=1)
                    for jr, e in zip(ev, first):
                        status[rows[jr]], which[rows[jr]] = EVENT, e
                        t_stop[jr] = t_hit[rows[jr]] = roots[jr, e]
                g_prev[rows] = g_new
                # output samples t_eval <= t_stop (+1e-12)
                k_new = np.searchsorted(t_eval, t_stop + 1e-12, side="right")
                cnt = k_new - k_out[rows]
                for m in range(int(cnt.max(initial=0))):
                    jm = np.flatnonzero(cnt > m)
                    idx = k_out[rows[jm]] + m
                    te = t_eval[idx]
                    yi = _hermite(t_old[jm], y_old[jm], f_old[jm], tn[jm], yn[jm], fn[jm], te)
                    at_end = te >= tn[jm]
                    yi[at_end] = yn[jm][at_end]
                    Y[rows[jm], idx] = yi
                k_out[rows] = np.maximum(k_out[rows], k_new)
                go = status[rows] == RUNNING
                fac = np.where(enj > 0, np.minimum(10.0, 0.9 * enj ** -0.2), 10.0)
                rg = rows[go]
                t[rg], y[rg], f[rg] = tn[go], yn[go], fn[go]
                h[rg] = hn[go] * fac[go]
                status[rg[t[rg] >= tf]] = DONE
            active = active[status[active] == RUNNING]

    wall = time.perf_counter() - wall0
    out = []
    for i in range(N):
        ti, Xi = t_eval[:k_out[i]], Y[i, :k_out[i]]
        keep = np.all(np.isfinite(Xi), axis=1)
        ti, Xi = ti[keep], Xi[keep]
        st, msg = "completed", "reached t_final"
        te = float(ti[-1]) if ti.size else 0.0
        if status[i] == EVENT:
            te = float(t_hit[i])
            st, msg = event_outcome(EVENT_NAMES[which[i]], te, sim)
        elif status[i] == FAILED:
            st, msg = "diverged", f"integrator failed at t = {te:.2f} s: {fail_msg[i]}"
        stats = dict(method="DOPRI5", nfev=int(nfev[i]), njev=0, nlu=0, wall_time=wall / N,
                     rtol=rtol, atol=atol, t_end=te, batch_size=N)
        out.append((ti, Xi, st, msg, stats))
    return out


def _event_root(sub: BatchLoop, spec: Spec, e: int, t0, y0, f0, t1, y1, f1,
                iterations: int = 50):
    """Bisection for the downward zero of event ``e`` on each row's interpolant."""
    lo, hi = t0.copy(), t1.copy()
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        gm = sub.events(_hermite(t0, y0, f0, t1, y1, f1, mid), spec)[:, e]
        up = gm >= 0
        lo = np.where(up, mid, lo)
        hi = np.where(up, hi, mid)
    return hi


# --------------------------------------------------------------------------- recording
def record_batch(loop: BatchLoop, results: list[tuple]) -> list[dict]:
    """Every signal of :func:`pfctl.simulate.record` for each scenario, evaluated in one
    vectorized pass over all samples of all scenarios."""
    b = loop.base
    lengths = [len(r[0]) for r in results]
    nthr = b.allocator.thrusters.n if b.allocator is not None else 0
    total = int(sum(lengths))
    if total == 0:
        return [_empty_record(nthr) for _ in results]
    rows = np.repeat(np.arange(len(results)), lengths)
    X = np.concatenate([r[1] for r in results if len(r[0])], axis=0)
    with np.errstate(all="ignore"):
        sub = loop.take(rows)
        sig = sub.evaluate(X)
        V1, V1dot = sub.V1_and_rate(sig)
    if nthr:
        sat = b.allocator.saturated(sig["f_cmd"], rtol=1e-6)
    else:
        sat = np.any(np.abs(sig["tau_cmd"]) >= b.vessel.tau_max, axis=1)
    full = dict(
        eta=X[:, 0:3], nu=X[:, 3:6], s=X[:, IX_S], path_xy=b.path.point(X[:, IX_S]),
        path_heading=sig["psi_c"] + 0.0 * X[:, IX_S],
        errors=np.stack([sig["s1"], sig["y1"], sig["psi_f"]], axis=-1),
        delta=sig["delta"] + 0.0 * X[:, IX_S], r_c=sig["kappa"] * sig["s_dot_applied"],
        tau_cmd=sig["tau_cmd"], tau=sig["tau"],
        thrust=sig["f"] if nthr else np.empty((total, 0)),
        thrust_cmd=sig["f_cmd"] if nthr else np.empty((total, 0)),
        V1=V1, V1dot=V1dot, phi=sig["phi"], z=sig["z"], saturated=sat)
    out, i0 = [], 0
    for r, m in zip(results, lengths):
        d = {"t": np.asarray(r[0], float)}
        for k in SIGNALS[1:]:
            d[k] = np.array(full[k][i0:i0 + m])
        out.append(d)
        i0 += m
    return out


def _empty_record(nthr: int) -> dict:
    shapes = dict(t=(), eta=(3,), nu=(3,), s=(), path_xy=(2,), path_heading=(),
                  errors=(3,), delta=(), r_c=(), tau_cmd=(3,), tau=(3,), thrust=(nthr,),
                  thrust_cmd=(nthr,), V1=(), V1dot=(), phi=(3,), z=(3,), saturated=())
    d = {k: np.empty((0,) + shapes[k]) for k in SIGNALS}
    d["saturated"] = np.zeros(0, bool)
    return d


def closest_many(path, xy: np.ndarray, resolution: float = 1.0) -> np.ndarray:
    """:meth:`pfctl.paths.Path.closest` for many points ``xy`` (k, 2) at once (same grid
    and golden-section refinement, so the same arc lengths) [m]."""
    xy = np.asarray(xy, float)
    n = int(min(max(path.length / resolution, 200), 200_000))
    s = np.linspace(0.0, path.length, n + 1)
    P = path.point(s)
    j = np.array([int(np.argmin(np.sum((P - p) ** 2, axis=-1))) for p in xy], int)
    lo, hi = s[np.maximum(j - 1, 0)], s[np.minimum(j + 1, n)]
    for _ in range(60):
        a = hi - 0.618033988749895 * (hi - lo)
        b = lo + 0.618033988749895 * (hi - lo)
        fa = np.sum((path.point(a) - xy) ** 2, axis=-1)
        fb = np.sum((path.point(b) - xy) ** 2, axis=-1)
        left = fa < fb
        hi = np.where(left, b, hi)
        lo = np.where(left, lo, a)
    return 0.5 * (lo + hi)


def initial_states(loop: BatchLoop, specs: list[Spec]) -> np.ndarray:
    """:meth:`ClosedLoop.initial_state` of each spec (n, n_states)."""
    b = loop.base
    X0 = np.zeros((len(specs), b.n_states))
    for i, s in enumerate(specs):
        i0 = s.simulation.initial
        X0[i, 0:6] = (i0.x, i0.y, i0.psi, i0.u, i0.v, i0.r)
    X0[:, IX_S] = closest_many(b.path, X0[:, 0:2])
    return X0


# --------------------------------------------------------------------------- driver
def batch_key(spec: Spec) -> str:
    """Specs with equal keys can be integrated in one batch: everything but the initial
    state and the plant's scale errors and current must agree."""
    d = spec.model_dump(mode="json")
    sim = d["simulation"]
    sim.pop("initial")
    for k in ("M_scale", "D_scale", "current"):
        sim["plant"].pop(k)
    return json.dumps(d, sort_keys=True)


def simulate_batch(specs: list[Spec], design) -> list[Trajectory]:
    """:func:`pfctl.simulate.simulate` for many specs sharing ``design``, in batches.

    Specs are grouped by :func:`batch_key`; RK45 groups are integrated together, other
    methods one at a time. Returns the trajectories in the order of ``specs``.
    """
    out: list[Trajectory | None] = [None] * len(specs)
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(specs):
        groups.setdefault(batch_key(s), []).append(i)
    for idx in groups.values():
        spec0 = specs[idx[0]]
        if pick_method(spec0) not in BATCHED_METHODS:
            for i in idx:
                out[i] = simulate(specs[i], design)
            continue
        group = [specs[i] for i in idx]
        loop = BatchLoop.from_specs(group, design)
        X0 = initial_states(loop, group)
        results = integrate_batch(loop, X0, spec0)
        datas = record_batch(loop, results)
        b = loop.base
        for i, s, res, data in zip(idx, group, results, datas):
            sim = s.simulation
            attrs = dict(law=sim.law, plant=sim.plant.model, status=res[2], message=res[3],
                         t_final=sim.t_final, output_rate=sim.output_rate,
                         tau_max=b.vessel.tau_max.tolist(),
                         thrust_max=(b.allocator.thrusters.f_max.tolist()
                                     if b.allocator is not None else []),
                         **{f"integrator_{k}": v for k, v in res[4].items()})
            if sim.controller != "kaminer":
                attrs["controller"] = sim.controller
            out[i] = Trajectory(data, attrs)
    return out
