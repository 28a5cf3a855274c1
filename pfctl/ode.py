"""An explicit Dormand-Prince 5(4) integrator with error control, events and sampling.

Why our own and not ``scipy.integrate.solve_ivp``: importing ``scipy.integrate`` costs
about a second on the target machines (it pulls in sparse linear algebra and special
functions), longer than the whole simulation, and its per-step overhead is as large as
the right-hand side of this 10-state loop. The method and the step control are the
textbook ones (Dormand and Prince 1980; Hairer, Norsett and Wanner, *Solving ODEs I*,
sec. II.4: error norm, step-size controller, initial step), checked against scipy's RK45
in the tests. Output samples come from the method's own continuous extension of order 4
(Shampine 1986, *Some practical Runge-Kutta formulas*, Math. Comp. 46; the coefficients of
scipy's RK45), built from the step's seven stages, so a sample is as accurate as the
step; events are located on it by bisection. (Until 2026-12 the samples came from the cubic Hermite
interpolant of the step's ends, error O(h^4) with a large constant: on sweep_mc's 1 s
steps it put sway-velocity samples 1e3 tolerances off the solution, and verify's Simpson
check rightly failed 2 of 1e5 runs; docs/theory.md sec. 6.11.) Stiff problems (the
paper's literal gains) still go to scipy's LSODA/Radau.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from math import sqrt

import numpy as np

# Dormand-Prince 5(4) tableau.
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = [
    [],
    [1 / 5],
    [3 / 40, 9 / 40],
    [44 / 45, -56 / 15, 32 / 9],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
]
_A_ROWS = [np.array(a, dtype=float) for a in _A]
"""The rows of ``_A`` as arrays, converted once (not at every stage)."""
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
# Difference between the 5th-order solution and the embedded 4th-order one (7 stages, FSAL).
_E = np.array([71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])


@dataclass(frozen=True)
class OdeResult:
    t: np.ndarray
    y: np.ndarray
    """(n_samples, n_states)."""
    t_events: list
    nfev: int
    nsteps: int
    success: bool
    message: str


_P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933,
     87487479700 / 32700410799],
    [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408,
     701980252875 / 199316789632],
    [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423]])
"""The continuous extension of order 4: on a step ``(t0, h)`` with stages ``K`` (7, n),
``y(t0 + theta h) = y0 + h sum_i K_i sum_j P_ij theta^(j+1)``; the rows sum to the
weights ``_B`` (and 0 for the seventh stage), so ``theta = 1`` gives the step's end."""


def _dense(y0, h, K, theta):
    """The continuous extension at ``theta = (t - t0)/h`` in [0, 1] (scalar, or (m, 1) for
    m samples); ``y0`` (n,), ``K`` (7, n) the step's stages."""
    th = np.asarray(theta, float)
    Q = _P.T @ K  # (4, n): the coefficients of theta, theta^2, theta^3, theta^4
    return y0 + h * (th * (Q[0] + th * (Q[1] + th * (Q[2] + th * Q[3]))))


def _norm(x):
    """RMS norm (``sqrt(mean(x^2))``, the same sum and division as ``np.mean``)."""
    return sqrt(float(np.add.reduce(x * x)) / x.size)


_C_LIST = _C.tolist()


def _first_step(fun, t0, y, f, rtol, atol, first_step):
    """The first step size (Hairer et al., sec. II.4, unless ``first_step`` is given) and
    the right-hand-side evaluations it took (0 or 1)."""
    if first_step is not None:
        return first_step, 0
    scale = atol + np.abs(y) * rtol
    d0, d1 = _norm(y / scale), _norm(f / scale)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    f1 = fun(t0 + h0, y + h0 * f)
    d2 = _norm((f1 - f) / scale) / h0
    h1 = max(1e-6, h0 * 1e-3) if max(d1, d2) <= 1e-15 else (0.01 / max(d1, d2)) ** 0.2
    return min(100 * h0, h1), 1


def _budget_spent(nsteps, max_steps, deadline, max_seconds, t, h):
    """Why the run must end before a step of ``h`` from ``t`` (None: it may go on)."""
    if nsteps >= max_steps:
        return f"too many steps ({max_steps})"
    if deadline is not None and time.perf_counter() > deadline:
        return f"wall-time budget ({max_seconds:g} s) exhausted"
    if h < 1e-12 * max(1.0, abs(t)):
        return f"step size underflow at t = {t:.6g}"
    return None


def _stages(fun, t, y, f, h, k):
    """One Dormand-Prince step of ``h`` from ``(t, y)``, ``f = fun(t, y)``: fills the stages
    ``k`` (7, n) and returns ``(y_new, f_new)``, ``f_new = k[6]``."""
    k[0] = f
    for i in range(1, 6):
        k[i] = fun(t + _C_LIST[i] * h, y + h * (np.dot(_A_ROWS[i], k[:i])))
    y_new = y + h * np.dot(_B, k[:6])
    f_new = fun(t + h, y_new)
    k[6] = f_new
    return y_new, f_new


def _error_norm(h, k, y, y_new, rtol, atol):
    """The step's scaled error estimate (<= 1: accepted)."""
    scale = atol + rtol * np.maximum(np.abs(y), np.abs(y_new))
    return _norm(h * np.dot(_E, k) / scale)


def _first_event(events, g_prev, t, t_new, y_end, y, h, k, as_list):
    """The earliest event crossing in the step ``(t, t_new)`` as ``(time, index)``, or None;
    ``g_prev`` (each event's value at ``t``) becomes the values at ``t_new``, ``y_end`` the
    state there (a list where ``as_list``)."""
    hit = None
    for j, g in enumerate(events):
        gv = g(t_new, y_end)
        if g_prev[j] >= 0 > gv:
            hi = _crossing(g, t, t_new, y, h, k, as_list)
            if hit is None or hi < hit[0]:
                hit = (hi, j)
        g_prev[j] = gv
    return hit


def _crossing(g, t, t_new, y, h, k, as_list):
    """Where the event ``g`` crosses zero downwards in the step ``(t, t_new)``: 50
    bisections on the step's continuous extension (``as_list``: ``g`` takes the state as a
    list of floats, :func:`dopri5_fast`'s events); the right end of the last bracket."""
    lo, hi = t, t_new
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        x = _dense(y, h, k, (mid - t) / h)
        if g(mid, x.tolist() if as_list else x) >= 0:
            lo = mid
        else:
            hi = mid
    return hi

class _Steps:
    """The accepted steps of one DOPRI5 run from ``(t0, y, f = fun(t0, y))`` towards
    ``tf`` (step control, budgets, retreat on a non-finite state), for :func:`dopri5` and
    :func:`dopri5_fast`, which differ only in what they do with a step (events, samples).

    Iterating yields ``(t, h, y, y_new, k)`` per accepted step (``k`` the stages, reused by
    the next step: read them before asking for it); a consumer that stops early breaks.
    ``nfev``, ``nsteps``, ``success`` and ``message`` say how the steps ended."""

    def __init__(self, fun, t0, tf, y, f, rtol, atol, first_step, max_steps, deadline,
                 max_seconds):
        self.fun, self.t0, self.tf, self.y, self.f = fun, t0, tf, y, f
        self.rtol, self.atol = rtol, atol
        self.max_steps, self.deadline, self.max_seconds = max_steps, deadline, max_seconds
        self.h, self.nfev = _first_step(fun, t0, y, f, rtol, atol, first_step)
        self.nsteps = 0
        self.success, self.message = True, "reached the end"

    def __iter__(self):
        fun, tf, rtol, atol = self.fun, self.tf, self.rtol, self.atol
        t, y, f, h = self.t0, self.y, self.f, self.h
        k = np.empty((7, y.size))
        while t < tf:
            h = min(h, tf - t)
            spent_on = _budget_spent(self.nsteps, self.max_steps, self.deadline,
                                     self.max_seconds, t, h)
            if spent_on is not None:
                self.success, self.message = False, spent_on
                return
            y_new, f_new = _stages(fun, t, y, f, h, k)
            self.nfev += 6
            if not (np.isfinite(y_new).all() and np.isfinite(f_new).all()):
                h *= 0.25
                if h < 1e-9:
                    self.success, self.message = False, f"non-finite state at t = {t:.6g}"
                    return
                continue
            en = _error_norm(h, k, y, y_new, rtol, atol)
            if en > 1.0:
                h *= max(0.2, 0.9 * en ** -0.2)
                continue
            self.nsteps += 1
            yield t, h, y, y_new, k
            fac = min(10.0, 0.9 * en ** -0.2) if en > 0 else 10.0
            t, y, f = t + h, y_new, f_new
            h *= fac


def dopri5(fun, t_span, y0, t_eval, rtol=1e-6, atol=1e-8, events=(), max_steps=1_000_000,
           first_step=None, max_seconds=None) -> OdeResult:
    """Integrate ``y' = fun(t, y)`` over ``t_span``; samples at ``t_eval``.

    ``events``: functions ``g(t, y)``; the run stops where any goes from >= 0 to < 0
    (all are terminal). Non-finite derivatives end the run with ``success=False``.
    Budgets (each ends the run with ``success=False`` and the samples so far): at most
    ``max_steps`` accepted steps, a step of at least ``1e-12 max(1, |t|)``, and, if given,
    ``max_seconds`` of wall time (a last resort for a right-hand side that is slow per
    call, e.g. a saturated allocation solving a least-squares problem each time).
    """
    deadline = None if max_seconds is None else time.perf_counter() + max_seconds
    t0, tf = map(float, t_span)
    y = np.asarray(y0, dtype=float).copy()
    t_eval = np.asarray(t_eval, dtype=float)
    n_states = y.size
    out_t, out_y = [], []
    k_out = 0
    n_eval = len(t_eval)
    while k_out < len(t_eval) and t_eval[k_out] <= t0:
        out_t.append(t_eval[k_out])
        out_y.append(y.copy())
        k_out += 1
    f = fun(t0, y)
    nfev = 1
    g_prev = [g(t0, y) for g in events]
    t_events: list[list[float]] = [[] for _ in events]
    run = _Steps(fun, t0, tf, y, f, rtol, atol, first_step, max_steps, deadline,
                 max_seconds)
    message = None
    for t, h, y, y_new, k in run:
        t_new = t + h
        hit = _first_event(events, g_prev, t, t_new, y_new, y, h, k, as_list=False)
        t_stop = hit[0] if hit else t_new
        k_new = k_out
        while k_new < n_eval and t_eval[k_new] <= t_stop + 1e-12:
            k_new += 1
        if k_new > k_out:  # the samples of this step, all at once
            te = t_eval[k_out:k_new]
            ys = _dense(y, h, k, (te[:, None] - t) / h)
            ys[te >= t_new] = y_new
            out_t.extend(te)
            out_y.extend(ys)
            k_out = k_new
        if hit:
            t_events[hit[1]].append(hit[0])
            message = "event"
            break
    return OdeResult(np.array(out_t), np.array(out_y, float).reshape(len(out_t), n_states),
                     [np.array(e) for e in t_events], nfev + run.nfev, run.nsteps,
                     run.success, message or run.message)


def dopri5_fast(fun, t_span, y0, t_eval, rtol=1e-6, atol=1e-8, events=(),
                max_steps=1_000_000, first_step=None, max_seconds=None) -> OdeResult:
    """:func:`dopri5` bitwise (the same stages, steps, samples and events), with less
    bookkeeping per step: the events ``g(t, y)`` take the state as a list of floats (the
    terminal limits of a run compute in floats anyway, :mod:`pfctl.simevents`), and the
    output samples are evaluated once at the end, vectorized over all samples, on the
    continuous extension of their step (:func:`_dense`: the step's coefficients ``_P^T K``
    by the same product, the polynomial by the same element-wise expression, so the same
    values). The stage arithmetic stays numpy's (its summation
    order decides the error estimate's rounding, and with it the step sizes: a change
    there moves results by the tolerance, not by round-off). Issue 16: events and
    sampling were ~40 % of a single run's time.
    """
    deadline = None if max_seconds is None else time.perf_counter() + max_seconds
    t0, tf = map(float, t_span)
    y = np.asarray(y0, dtype=float).copy()
    t_eval = np.asarray(t_eval, dtype=float)
    te_list = t_eval.tolist()
    n_eval = len(te_list)
    k_out = 0
    while k_out < n_eval and te_list[k_out] <= t0:
        k_out += 1
    n_first = k_out  # samples at or before t0: the initial state
    f = fun(t0, y)
    nfev = 1
    yl = y.tolist()
    g_prev = [g(t0, yl) for g in events]
    t_events: list[list[float]] = [[] for _ in events]
    steps: list[tuple] = []  # (samples, t, h, y, y_new, _P^T K) of steps with samples
    run = _Steps(fun, t0, tf, y, f, rtol, atol, first_step, max_steps, deadline,
                 max_seconds)
    message = None
    for t, h, y, y_new, k in run:
        t_new = t + h
        hit = _first_event(events, g_prev, t, t_new, y_new.tolist(), y, h, k, as_list=True)
        t_stop = hit[0] if hit else t_new
        k_new = k_out
        while k_new < n_eval and te_list[k_new] <= t_stop + 1e-12:
            k_new += 1
        if k_new > k_out:
            steps.append((k_new - k_out, t, h, y, y_new, _P.T @ k))
            k_out = k_new
        if hit:
            t_events[hit[1]].append(hit[0])
            message = "event"
            break
    out_y = np.empty((k_out, np.size(y0)))
    out_y[:n_first] = np.asarray(y0, dtype=float)
    if steps:
        cols = list(zip(*steps))
        idx = np.repeat(np.arange(len(steps)), cols[0])
        T0 = np.array(cols[1])[idx][:, None]
        H = np.array(cols[2])[idx][:, None]
        Y0, Y1 = np.array(cols[3])[idx], np.array(cols[4])[idx]
        Q = np.array(cols[5])[idx]  # (samples, 4, n)
        te = t_eval[n_first:k_out][:, None]
        th = (te - T0) / H
        ys = Y0 + H * (th * (Q[:, 0] + th * (Q[:, 1] + th * (Q[:, 2] + th * Q[:, 3]))))
        at_end = te[:, 0] >= (T0 + H)[:, 0]
        ys[at_end] = Y1[at_end]
        out_y[n_first:] = ys
    return OdeResult(t_eval[:k_out].copy(), out_y, [np.array(e) for e in t_events],
                     nfev + run.nfev, run.nsteps, run.success, message or run.message)


# --------------------------------------------------------------------------- many rows
@dataclass(frozen=True)
class RowsResult:
    """One row of :func:`dopri5_rows`: samples, how it ended and its cost."""

    t: np.ndarray
    y: np.ndarray
    """(n_samples, n_states); samples up to the end (non-finite ones included)."""
    status: str
    """``"done"`` (reached the end), ``"event"`` or ``"failed"``."""
    event: int
    """Index of the terminal event that ended the row (-1: none)."""
    t_event: float
    message: str
    """Why a failed row failed (empty otherwise)."""
    nfev: int
    nsteps: int


def _norm_rows(x):
    """RMS over the last axis (the error norm of :func:`dopri5`, for each row)."""
    return np.sqrt(np.mean(x * x, axis=-1))


def _dense_rows(t0, y0, h, K, t):
    """:func:`_dense` for each row's step: ``t0, h, t`` (k,), ``y0`` (k, n), ``K`` (7, k,
    n) the rows' stages."""
    th = ((t - t0) / h)[:, None]
    Q = np.einsum("sj,skn->jkn", _P, K)  # (4, k, n)
    return y0 + h[:, None] * (th * (Q[0] + th * (Q[1] + th * (Q[2] + th * Q[3]))))


_B_ARR = np.asarray(_B, float)
_E_ARR = np.asarray(_E, float)
RUNNING, DONE, EVENT, FAILED = 0, 1, 2, 3
"""Status codes of a row while :func:`dopri5_rows` runs."""


def dopri5_rows(rhs, events, Y0, t_eval, rtol=1e-6, atol=1e-8, max_steps=1_000_000):
    """:func:`dopri5` for many autonomous initial-value problems at once, from ``t = 0``.

    ``rhs(rows, Y) -> dY/dt`` and ``events(rows, Y) -> G`` evaluate the rows ``rows`` (an
    index array into ``Y0``) at states ``Y`` (k, n); ``G`` (k, n_events), a terminal event
    fires where a column goes from >= 0 to < 0. Each row follows :func:`dopri5` exactly:
    same tableau, initial step (Hairer et al., sec. II.4), error norm, step-size control,
    retreat by 4 on a non-finite state (failing below 1e-9 s), events by bisection on the
    continuous extension, and output sampling, each with its own time and step; rows
    that are done are masked out. So a row's result equals the one-at-a-time result to
    round-off, with the same number of steps, and the cost of each numpy call is spread
    over the rows.

    Returns ``(results, wall)``: one :class:`RowsResult` per row and the wall time [s].
    """
    t_eval = np.asarray(t_eval, float)
    n_out = t_eval.size
    tf = float(t_eval[-1])
    N, n = Y0.shape
    wall0 = time.perf_counter()
    every = np.arange(N)

    Y = np.full((N, n_out, n), np.nan)
    y = np.array(Y0, float)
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
        f = rhs(every, y)
        nfev += 1
        g_prev = events(every, y)
        scale = atol + np.abs(y) * rtol
        d0, d1 = _norm_rows(y / scale), _norm_rows(f / scale)
        h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / d1)
        f1 = rhs(every, y + h0[:, None] * f)
        nfev += 1
        d2 = _norm_rows((f1 - f) / scale) / h0
        dm = np.maximum(d1, d2)
        h1 = np.where(dm <= 1e-15, np.maximum(1e-6, h0 * 1e-3), (0.01 / dm) ** 0.2)
        h = np.minimum(100 * h0, h1)

        status[t >= tf] = DONE
        active = np.flatnonzero(status == RUNNING)
        K = np.empty((7, N, n))
        while active.size:
            # per-row guards of dopri5, in its order
            ta = t[active]
            over = nsteps[active] >= max_steps
            ha = np.minimum(h[active], tf - ta)
            small = ~over & (ha < 1e-12 * np.maximum(1.0, np.abs(ta)))
            for j in np.flatnonzero(over | small):
                i = active[j]
                status[i] = FAILED
                fail_msg[i] = (f"too many steps ({max_steps})" if over[j] else
                               f"step size underflow at t = {t[i]:.6g}")
            if (over | small).any():
                keep = ~(over | small)
                active, ta, ha = active[keep], ta[keep], ha[keep]
                if not active.size:
                    break
            ya, fa = y[active], f[active]
            k = active.size
            Ka = K[:, :k]
            Ka[0] = fa
            hc = ha[:, None]
            for stage in range(1, 6):
                yi = ya + hc * np.einsum("s,skn->kn", _A_ROWS[stage], Ka[:stage])
                Ka[stage] = rhs(active, yi)
            y_new = ya + hc * np.einsum("s,skn->kn", _B_ARR, Ka[:6])
            f_new = rhs(active, y_new)
            Ka[6] = f_new
            nfev[active] += 6
            finite = np.all(np.isfinite(y_new), axis=1) & np.all(np.isfinite(f_new), axis=1)
            err = hc * np.einsum("s,skn->kn", _E_ARR, Ka)
            scale = atol + rtol * np.maximum(np.abs(ya), np.abs(y_new))
            en = _norm_rows(err / scale)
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
                t_old, y_old = ta[ja], ya[ja]
                hn, yn, fn, enj = ha[ja], y_new[ja], f_new[ja], en[ja]
                tn = t_old + hn
                nsteps[rows] += 1
                # terminal events: g from >= 0 to < 0, located on the interpolant
                g_new = events(rows, yn)
                hit = (g_prev[rows] >= 0) & (g_new < 0)
                t_stop = tn.copy()
                ev = np.flatnonzero(hit.any(axis=1))
                if ev.size:
                    roots = np.full(hit.shape, np.inf)
                    for e in range(hit.shape[1]):
                        rr = ev[hit[ev, e]]
                        if rr.size:
                            roots[rr, e] = _event_root_rows(
                                events, rows[rr], e, t_old[rr], y_old[rr], hn[rr],
                                Ka[:, ja[rr]], tn[rr])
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
                    yi = _dense_rows(t_old[jm], y_old[jm], hn[jm], Ka[:, ja[jm]], te)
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
    names = {DONE: "done", EVENT: "event", FAILED: "failed"}
    out = [RowsResult(t_eval[:k_out[i]], Y[i, :k_out[i]], names[int(status[i])],
                      int(which[i]), float(t_hit[i]), fail_msg.get(i, ""), int(nfev[i]),
                      int(nsteps[i]))
           for i in range(N)]
    return out, wall


def _event_root_rows(events, rows, e, t0, y0, h, K, t1, iterations: int = 50):
    """Bisection for the downward zero of event ``e`` on each row's continuous extension
    (:func:`_dense_rows`)."""
    lo, hi = t0.copy(), t1.copy()
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        gm = events(rows, _dense_rows(t0, y0, h, K, mid))[:, e]
        up = gm >= 0
        lo = np.where(up, mid, lo)
        hi = np.where(up, hi, mid)
    return hi
