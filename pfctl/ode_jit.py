"""The compiled Dormand-Prince 5(4) loop over many rows (numba): :func:`dopri5_rows`.

For each row (scenario) the loop of :func:`pfctl.ode.dopri5_rows`, in the same steps and
order: same tableau, initial step (Hairer et al., sec. II.4), RMS error norm, step-size
control, retreat by 4 on a non-finite state (failing below 1e-9 s), the step and underflow
budgets, terminal events (those of :meth:`pfctl.closedloop.ClosedLoop.events`) by 50
bisections on the method's continuous extension (:func:`pfctl.ode._dense`), and output
samples from it; the right-hand
side is the compiled kernel :func:`pfctl.kernel_jit.rhs_into`. Rows are integrated one
after the other, so a row's result does not depend on the batch it is in (tested
bitwise). Only :func:`pfctl.simulate.simulate_many` with ``compiled=True`` (the sweep)
calls it; see :mod:`pfctl.kernel_jit` for the contract and the cost of loading.
"""

from __future__ import annotations

import time
from math import isfinite, sqrt

import numpy as np

from .kernel_jit import (
    N_STATES,
    available,
    events_into,
    events_y1,
    jit,
    jit_kernel,
    pack,
    rhs_into,
    rhs_y1,
    set_limits,
    trivial_pack,
)

KERNEL_SHA256 = "2707cb06abb48e3f5de9511175957a3b7f06058047ed20c803cef175914f196f"
"""sha256 of ``pfctl/kernel_jit.py``. numba's on-disk cache (``cache=True``) keys a
compiled function by its own source file only, and the functions here carry the kernel
compiled into them (:func:`pfctl.kernel_jit.rhs_y1` is inlined): after an edit of
``kernel_jit.py`` alone they would keep loading the old kernel from the cache.
``tests/test_kernel_jit.py`` fails until this value is updated, and updating it changes
this file, which recompiles them."""

RUNNING, DONE, EVENT, FAILED = 0, 1, 2, 3
"""Row status codes (those of :func:`pfctl.ode.dopri5_rows`)."""
FAIL_STEPS, FAIL_UNDERFLOW, FAIL_NONFINITE = 1, 2, 3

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
"""The continuous extension's coefficients, written here (numba's cache freezes a global
and tracks only this file's source) as :mod:`pfctl.ode` has them (tested equal)."""


@jit_kernel
def _dense_coeffs(K, Q):
    """The continuous extension's polynomial coefficients of one step into ``Q`` (4, n):
    ``Q[j, i] = sum_s _P[s, j] K[s, i]`` (summed over the stages in order), once per step
    that needs them (:func:`_dense_at`)."""
    for i in range(K.shape[1]):
        q0 = q1 = q2 = q3 = 0.0
        for s in range(7):
            q0 += _P[s, 0] * K[s, i]
            q1 += _P[s, 1] * K[s, i]
            q2 += _P[s, 2] * K[s, i]
            q3 += _P[s, 3] * K[s, i]
        Q[0, i], Q[1, i], Q[2, i], Q[3, i] = q0, q1, q2, q3


@jit_kernel
def _dense_at(y0, h, Q, theta, out):
    """:func:`pfctl.ode._dense` at one ``theta`` into ``out``, from :func:`_dense_coeffs`."""
    for i in range(y0.size):
        out[i] = y0[i] + h * (theta * (Q[0, i] + theta * (Q[1, i] + theta * (
            Q[2, i] + theta * Q[3, i]))))


@jit
def _dense_into(y0, h, K, theta, out):
    """:func:`pfctl.ode._dense` at one ``theta`` into ``out`` (:func:`_dense_coeffs` and
    :func:`_dense_at`)."""
    Q = np.empty((4, y0.size))
    _dense_coeffs(K, Q)
    _dense_at(y0, h, Q, theta, out)


@jit_kernel
def _rms(x):
    acc = 0.0
    for i in range(x.size):
        acc += x[i] * x[i]
    return sqrt(acc / x.size)



_A = np.array([[0.0, 0.0, 0.0, 0.0, 0.0],
               [1 / 5, 0.0, 0.0, 0.0, 0.0],
               [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
               [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
               [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
               [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656]])
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])
"""The Dormand-Prince 5(4) tableau of :mod:`pfctl.ode`."""


N_WORK = 19
"""Rows of :func:`_row`'s work array (``(N_WORK, n)``): the state, the stages, the
continuous extension's coefficients and the step's vectors."""


@jit_kernel
def _row(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, y0, t_eval, rtol, atol,
         max_steps, Y, info, tinfo, W, G):
    """One row of :func:`pfctl.ode.dopri5_rows` (the same steps, in the same order):
    samples into ``Y`` (n_out, 7); ``info = [k_out, status, event, nfev, nsteps, fail]``,
    ``tinfo = [t_hit, t_fail]``.

    Lean where it changes no number: the kernel inlined (:func:`pfctl.kernel_jit.rhs_y1`),
    the events of an accepted step from the cross-track error its last stage computed at
    the new state (:func:`pfctl.kernel_jit.events_y1`), the continuous extension's
    coefficients formed once per step that has a sample or an event to locate, and the
    step's samples found by a forward scan of ``t_eval`` (sorted) from the last one. No
    reference counting and no allocation here (as the kernel, :func:`pfctl.kernel_jit.
    jit_kernel`): the vectors are rows of the caller's work arrays ``W`` (N_WORK, n) and
    ``G`` (3, 4)."""
    n = y0.size
    n_out = t_eval.size
    tf = t_eval[n_out - 1]
    y, f, tmp, yi, y_new, err, f1, f_new = W[0], W[1], W[2], W[3], W[4], W[5], W[6], W[7]
    K, Q = W[8:15], W[15:19]
    g_prev, g_new, gm = G[0], G[1], G[2]
    for i in range(n):
        y[i] = y0[i]
    k_out = 0
    while k_out < n_out and t_eval[k_out] <= 0.0:
        for i in range(n):
            Y[k_out, i] = y[i]
        k_out += 1
    rhs_y1(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, y, f)
    nfev = 1
    events_into(path, sc, y, g_prev)
    for i in range(n):
        tmp[i] = atol + abs(y[i]) * rtol
    for i in range(n):
        err[i] = y[i] / tmp[i]
    d0 = _rms(err)
    for i in range(n):
        err[i] = f[i] / tmp[i]
    d1 = _rms(err)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    for i in range(n):
        yi[i] = y[i] + h0 * f[i]
    rhs_y1(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, yi, f1)
    nfev += 1
    for i in range(n):
        err[i] = (f1[i] - f[i]) / tmp[i]
    d2 = _rms(err) / h0
    dm = d1 if d1 > d2 else d2
    h1 = max(1e-6, h0 * 1e-3) if dm <= 1e-15 else (0.01 / dm) ** 0.2
    h = min(100 * h0, h1)
    t = 0.0
    status, event, nsteps, fail = RUNNING, -1, 0, 0
    t_hit, t_fail = 0.0, 0.0
    if t >= tf:
        status = DONE
    while status == RUNNING:
        if nsteps >= max_steps:
            status, fail, t_fail = FAILED, FAIL_STEPS, t
            break
        ha = min(h, tf - t)
        if ha < 1e-12 * max(1.0, abs(t)):
            status, fail, t_fail = FAILED, FAIL_UNDERFLOW, t
            break
        for i in range(n):
            K[0, i] = f[i]
        for stage in range(1, 6):
            for i in range(n):
                acc = 0.0
                for q in range(stage):
                    acc += _A[stage, q] * K[q, i]
                yi[i] = y[i] + ha * acc
            rhs_y1(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, yi, K[stage])
        for i in range(n):
            acc = 0.0
            for q in range(6):
                acc += _B[q] * K[q, i]
            y_new[i] = y[i] + ha * acc
        y1_new = rhs_y1(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, y_new, f_new)
        for i in range(n):
            K[6, i] = f_new[i]
        nfev += 6
        finite = True
        for i in range(n):
            if not (isfinite(y_new[i]) and isfinite(f_new[i])):
                finite = False
        for i in range(n):
            acc = 0.0
            for q in range(7):
                acc += _E[q] * K[q, i]
            err[i] = ha * acc
            ay, an = abs(y[i]), abs(y_new[i])
            err[i] = err[i] / (atol + rtol * (ay if ay > an else an))
        en = _rms(err)
        if not finite:
            h = ha * 0.25
            if h < 1e-9:
                status, fail, t_fail = FAILED, FAIL_NONFINITE, t
            continue
        if en > 1.0:
            h = ha * max(0.2, 0.9 * en ** -0.2)
            continue
        tn = t + ha
        nsteps += 1
        events_y1(sc, y1_new, y_new, g_new)
        t_stop = tn
        best = np.inf
        have_q = False
        for e in range(4):
            if g_prev[e] >= 0 and g_new[e] < 0:  # bisection on the interpolant
                if not have_q:
                    _dense_coeffs(K, Q)
                    have_q = True
                lo, hi = t, tn
                for _ in range(50):
                    mid = 0.5 * (lo + hi)
                    _dense_at(y, ha, Q, (mid - t) / ha, yi)
                    events_into(path, sc, yi, gm)
                    if gm[e] >= 0:
                        lo = mid
                    else:
                        hi = mid
                if hi < best:
                    best, event = hi, e
        if best < np.inf:
            status, t_hit, t_stop = EVENT, best, best
        for e in range(4):
            g_prev[e] = g_new[e]
        k_new = k_out  # np.searchsorted(t_eval, t_stop + 1e-12, side="right")
        t_last = t_stop + 1e-12
        while k_new < n_out and not t_last < t_eval[k_new]:
            k_new += 1
        for idx in range(k_out, k_new):
            te = t_eval[idx]
            if te >= tn:
                for i in range(n):
                    Y[idx, i] = y_new[i]
            else:
                if not have_q:
                    _dense_coeffs(K, Q)
                    have_q = True
                _dense_at(y, ha, Q, (te - t) / ha, Y[idx])
        if k_new > k_out:
            k_out = k_new
        if status == RUNNING:
            fac = min(10.0, 0.9 * en ** -0.2) if en > 0 else 10.0
            t = tn
            for i in range(n):
                y[i] = y_new[i]
                f[i] = f_new[i]
            h = ha * fac
            if t >= tf:
                status = DONE
    info[0], info[1], info[2], info[3], info[4], info[5] = (k_out, status, event, nfev,
                                                            nsteps, fail)
    tinfo[0], tinfo[1] = t_hit, t_fail


@jit
def _rows(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, rows, Y0, t_eval, rtol, atol,
          max_steps):
    N = Y0.shape[0]
    Y = np.full((N, t_eval.size, Y0.shape[1]), np.nan)
    info = np.zeros((N, 6), np.int64)
    tinfo = np.zeros((N, 2))
    W = np.empty((N_WORK, Y0.shape[1]))
    G = np.empty((3, 4))
    for j in range(N):
        _row(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, rows[j], Y0[j], t_eval, rtol,
             atol, max_steps, Y[j], info[j], tinfo[j], W, G)
    return Y, info, tinfo


def dopri5_rows(loop, Y0, t_eval, max_cross_track: float, max_speed: float, rtol=1e-6,
                atol=1e-8, max_steps=1_000_000):
    """:func:`pfctl.ode.dopri5_rows` of the started ``loop`` (one plant row per row of
    ``Y0``), compiled; the events of :meth:`pfctl.closedloop.ClosedLoop.events`. Returns
    ``(results, wall)`` as :func:`pfctl.ode.dopri5_rows` does. Raises
    :class:`pfctl.kernel.KernelNotCovered` for a loop outside :func:`uncovered`."""
    from .ode import RowsResult

    packed = pack(loop)
    set_limits(packed[1], max_cross_track, max_speed)
    t_eval = np.ascontiguousarray(t_eval, float)
    wall0 = time.perf_counter()
    Y, info, tinfo = _rows(*packed, np.ascontiguousarray(Y0, float), t_eval, float(rtol),
                           float(atol), int(max_steps))
    wall = time.perf_counter() - wall0
    names = {DONE: "done", EVENT: "event", FAILED: "failed"}
    out = []
    for i in range(len(Y0)):
        k, st, ev, nfev, nst, fail = (int(v) for v in info[i])
        tf_ = float(tinfo[i, 1])
        msg = {FAIL_STEPS: f"too many steps ({max_steps})",
               FAIL_UNDERFLOW: f"step size underflow at t = {tf_:.6g}",
               FAIL_NONFINITE: f"non-finite state at t = {tf_:.6g}"}.get(fail, "")
        out.append(RowsResult(t_eval[:k], Y[i, :k], names[st], ev, float(tinfo[i, 0]), msg,
                              nfev, nst))
    return out, wall


def warm() -> None:
    """Load (or compile, once per source change) the compiled functions into this process:
    one call on a trivial row (the sweep's workers call it in their initializer)."""
    if available():
        _rows(*trivial_pack(), np.zeros((1, N_STATES)), np.zeros(1), 1e-6, 1e-8, 10)


@jit
def _euler(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, X, dt, n):
    log = np.empty((n, 2 * X.size))
    dX = np.empty(X.size)
    for k in range(n):
        rhs_into(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, X, dX)
        log[k, :X.size] = X
        log[k, X.size:] = dX
        X = X + dt * dX
    return X, log


def euler(loop, X0, t_final: float, rate: float = 50.0):
    """The naive baseline of ``make bench`` (:func:`pfctl.bench.naive_euler`) compiled:
    fixed-step explicit Euler at ``rate`` Hz on the compiled rhs of the started one-row
    ``loop``, logging state and rate of every step into a preallocated array. Returns
    ``(X_final, log)``."""
    packed = pack(loop)
    n = int(round(t_final * rate))
    return _euler(*packed[:-1], packed[-1][0], np.array(X0, float), 1.0 / rate, n)
