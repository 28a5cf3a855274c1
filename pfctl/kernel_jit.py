"""The scalar kernel compiled (numba); the DOPRI5 loop over rows is :mod:`pfctl.ode_jit`.

Why: after the vectorized verify and the batched engine, a sweep's integration is still
tens of ms of Python per scenario. The physical cost is far lower (one rhs evaluation is
~480 floating-point operations), so the sweep's integration runs as one compiled
function (:func:`pfctl.ode_jit.dopri5_rows`): for each row (scenario) the Dormand-Prince
5(4) loop of :func:`pfctl.ode.dopri5_rows` (same tableau, initial step, error norm, step control,
retreat on a non-finite state, terminal events by bisection on the method's continuous
extension, output samples from it), on the right-hand side of :mod:`pfctl.kernel`
written again in the same expressions. A row's result does not depend on the batch.

Contract (:func:`uncovered`): :mod:`pfctl.kernel`'s contract (laws
:data:`pfctl.kernel.KERNEL_LAWS`, plants :data:`pfctl.kernel.KERNEL_PLANTS`, no turning
current, the ILOS + PID baseline refused), and besides: no thrust (shaft-speed) states or
controller states (7 states), and an allocator solved by active-set enumeration (at most
:data:`pfctl.allocation.MAX_ENUM_THRUSTERS` thrusters: the same elementwise candidate and
KKT-violation arithmetic as :meth:`pfctl.allocation.Allocator.solve_box`). Anything else
raises :class:`pfctl.kernel.KernelNotCovered`; :func:`pfctl.simulate.simulate_many` then
integrates the batch as before. Without numba (:func:`available` False) nothing here
runs and the pure-Python kernel and the batched reference remain the engines.

Where it pays: numba's on-disk cache (``cache=True``) makes the first call of a process
cost ~0.5 s (a cold compile several seconds, once per source change), far more than a
single run's whole integration; so only sweeps use it (:func:`pfctl.simulate.simulate_many`
with ``compiled=True``, and the sweep's warm workers load it once,
:func:`pfctl.ode_jit.warm`).
``tests/test_kernel_jit.py`` checks the compiled rhs against :func:`pfctl.kernel.make_rhs`
and whole runs against the batched reference.

Cost (``make bench``): ~170 ns an evaluation, in the same expressions as the scalar kernel
(no ``fastmath``: the same bits as before the lean rewrite). What it took: no temporary
arrays, packed constants read by index, the rhs inlined into the integrator, and no
reference counting in the kernel's functions (:func:`jit_kernel`), which was half the
cost. An edit here must update :data:`pfctl.ode_jit.KERNEL_SHA256` (numba's cache does not
see that the integrator carries this kernel; a test says so).
"""

from __future__ import annotations

import os
from math import asin, cos, floor, isfinite, pi, sin, sqrt

import numpy as np

from .allocation import MAX_ENUM_THRUSTERS
from .kernel import KernelNotCovered
from .kernel import uncovered as kernel_uncovered

DISABLE_ENV = "PFCTL_NO_JIT"
"""Set to 1 to keep the compiled engine off (the sweep then uses the batched reference),
e.g. to reproduce a table made without numba."""

try:  # numba is optional: without it the compiled engine is simply not available
    if os.environ.get(DISABLE_ENV) == "1":
        raise ImportError(DISABLE_ENV)
    from numba import __version__ as _numba_version
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is not installed
    njit = None
    _numba_version = "0"

NRT_OFF_CHECKED = ((0, 68), (0, 68))
"""The numba versions (first, last minor) on which the kernel runs with numba's private
``_nrt=False`` option (:func:`jit_kernel`); outside them the kernel keeps numba's reference
counting: the same arithmetic and bits, ~2x slower, and nothing relies on a private option
a later numba may drop or change."""


def _nrt_off_options() -> dict:
    """``{"_nrt": False}`` on the checked numba versions, else ``{}``."""
    try:
        version = tuple(int(part) for part in _numba_version.split(".")[:2])
    except ValueError:  # a development version string: keep numba's defaults
        return {}
    low, high = NRT_OFF_CHECKED
    return {"_nrt": False} if low <= version <= high else {}


def available() -> bool:
    """True when numba is importable (and not disabled by ``PFCTL_NO_JIT=1``)."""
    return njit is not None


def jit(fn):
    """``numba.njit(cache=True)`` (identity without numba)."""
    return njit(cache=True, nogil=True)(fn) if njit is not None else fn


def jit_kernel(fn=None, *, inline=False):
    """:func:`jit` for the kernel's own functions: without numba's reference counting
    (``_nrt=False``; they allocate nothing, and their arrays are borrowed from the caller
    for the call), ``inline``: inlined into every compiled caller (LLVM ``alwaysinline``).

    Why: numba counts references to every array argument on entry and exit of a
    function, atomic operations that its pruning pass does not remove here; with the
    kernel's 13 arrays that was ~15 atomic pairs and ~190 ns of an evaluation's ~360 ns
    (the arithmetic is unchanged, so are the bits)."""
    if fn is None:
        return lambda f: jit_kernel(f, inline=inline)
    if njit is None:
        return fn
    return njit(cache=True, nogil=True, forceinline=inline, **_nrt_off_options())(fn)


TWO_PI = 2.0 * pi
_SINC_EPS = float(np.finfo(float).eps)
N_STATES = 7
# indices into the scalar parameter vector ``sc``
(_LEN, _CLOSED, _THETA, _K1, _K2, _THA, _EPS, _GAM, _UD, _VD, _SIGN, _BETA, _VDES, _PMIN,
 _PMAX, _TWOMU, _FF, _MAXCT, _MAXSP, _VLEN, _ALLOC, _LIMIT, _TRUTH, _TM0, _TM1, _TM2) = range(26)
N_SC = 26
# columns of the per-row parameters ``rows``: Minv (9), D (9), E (9), m11, m22, m23, cx, cy, k0
_R_MINV, _R_D, _R_E, _R_M, _R_C, _R_K0 = 0, 9, 18, 27, 30, 32
N_ROW = 33


JIT_LAWS = ("feedforward", "paper")
"""The laws :func:`_law` implements: its own list (a law added to
:data:`pfctl.kernel.KERNEL_LAWS` is refused here until it has its branch; never run as
another law)."""


def uncovered(loop) -> str | None:
    """Why the compiled engine does not cover ``loop`` (None: it does)."""
    why = kernel_uncovered(loop) if loop.rows.n == 1 else kernel_uncovered(loop.take([0]))
    if why is not None:
        return why
    if loop.controller.law not in JIT_LAWS:
        return f"law {loop.controller.law!r} is not compiled; {', '.join(JIT_LAWS)} are"
    if loop.n_states != N_STATES:
        return f"{loop.n_states} states (thrust or controller states) are not compiled"
    if loop.allocator is not None and loop.allocator.sets is None:
        return f"more than {MAX_ENUM_THRUSTERS} thrusters (per-row BVLS) are not compiled"
    if not available():
        return "numba is not installed (or PFCTL_NO_JIT=1)"
    return None


def _flat(A) -> np.ndarray:
    return np.array(np.asarray(A, float).ravel())


def _own(a) -> np.ndarray:
    """A writable C-contiguous float copy."""
    return np.array(a, float, order="C")


def _ro(a) -> np.ndarray:
    """``a`` as a read-only C-contiguous float array, without a copy where it is one
    already (the allocator's shared active-set maps, ~350 kB for six thrusters, are
    read-only; numba types read-only arrays apart, so these four are always read-only)."""
    v = np.ascontiguousarray(a, float).view()
    v.flags.writeable = False
    return v


def pack(loop):
    """The arrays the compiled functions take, from a started loop (``rows.k0`` set):
    ``(path (5, m), sc (N_SC,), law (8, 9), alloc arrays..., rows (k, N_ROW))``."""
    why = uncovered(loop)
    if why is not None:
        raise KernelNotCovered(why)
    if loop.rows.k0 is None:
        raise KernelNotCovered("the loop is not started (no heading branch k0)")
    p, ctrl, ves = loop.path, loop.controller, loop.vessel
    kin = ctrl.kin
    path = np.ascontiguousarray(np.array([p.s0, p.x0, p.y0, p.h0, p.k], float))
    tm = np.asarray(ves.tau_max, float)
    sc = np.array([  # in the order of the indices _LEN ... _TM2
        p.length, float(bool(p.closed)), float(p.total_turning), kin.K1, kin.K2,
        kin.theta_a, kin.eps, kin.gamma, kin.u_d, kin.v_d, kin.sign, kin.beta, kin.V_d,
        ctrl.p_min, ctrl.p_max, 2.0 * float(ctrl.mu), float(ctrl.law == "feedforward"),
        0.0, 0.0, ves.length, 0.0, float(bool(loop.limit)), float(loop.rows.M is not None),
        tm[0], tm[1], tm[2]], float)
    Dq_nom = ves.D0 + sum((q * Dk for q, Dk in zip(ves.q_nominal, ves.Dq)), np.zeros((3, 3)))
    law = np.ascontiguousarray(np.array([
        _flat(ctrl.W_ends[0] @ ctrl.P), _flat(ctrl.W_ends[1] @ ctrl.P), _flat(ctrl.PinvKz),
        _flat(ctrl.Pinv), _flat(ctrl.Binv), _flat(ves.B_u), _flat(-ves.Minv @ Dq_nom),
        _flat(-ves.Minv @ ves.D1)]))
    alloc = loop.allocator
    if alloc is not None:
        sc[_ALLOC] = 1.0
        s = alloc.sets
        al = (*(_own(a) for a in (alloc.T_pinv, alloc.f_max, alloc.thrusters.T)),
              *(_ro(a) for a in (s.GH, s.ce, s.free, s.signT)))
    else:
        z2 = _ro(np.zeros((1, 1)))
        al = (np.zeros((1, 3)), np.zeros(1), np.zeros((3, 1)), z2, z2, z2, z2)
    pr = loop.rows
    k = pr.n
    rows = np.zeros((k, N_ROW))
    if pr.M is not None:
        rows[:, _R_MINV:_R_MINV + 9] = pr.Minv.reshape(k, 9)
        rows[:, _R_D:_R_D + 9] = pr.D.reshape(k, 9)
        rows[:, _R_M] = pr.M[:, 0, 0]
        rows[:, _R_M + 1] = pr.M[:, 1, 1]
        rows[:, _R_M + 2] = pr.M[:, 1, 2]
    else:
        rows[:, _R_MINV:_R_MINV + 9] = _flat(ves.Minv)
        rows[:, _R_D:_R_D + 9] = _flat(Dq_nom)
        rows[:, _R_E:_R_E + 9] = _flat(ves.D1)
    rows[:, _R_C:_R_C + 2] = np.asarray(pr.current, float).reshape(k, 2)
    rows[:, _R_K0] = np.asarray(pr.k0, float).reshape(k)
    return (path, sc, law, *al, np.ascontiguousarray(rows))


@jit_kernel
def _segment(path, n, s):
    """The segment of arc length ``s``: ``np.searchsorted(s0, s, side="right") - 1``
    clipped to ``[0, n - 1]`` (the same index, NaN last as numpy sorts it), by bisection
    on the row ``path[0] = s0`` in place."""
    if n <= 1:
        return 0
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) >> 1
        if s < path[0, mid]:
            hi = mid
        else:
            lo = mid + 1
    i = lo - 1
    return 0 if i < 0 else (n - 1 if i >= n else i)


@jit_kernel
def _errors(path, sc, k0, x, y, psi, s):
    """:func:`pfctl.kernel.make_path_errors` (started: ``k0`` given): ``(s1, y1, psi_f,
    kappa)``."""
    length, closed, theta = sc[_LEN], sc[_CLOSED] > 0.0, sc[_THETA]
    n = path.shape[1]
    lift, sl = 0.0, 0.0
    if closed:
        nt = floor(s / length)
        sl = s - nt * length
        lift = nt * theta
        s = s % length
    elif s < 0.0:
        s = 0.0
    elif s > length:
        s = length
    i = _segment(path, n, s)
    sig = s - path[0, i]
    h, kk = path[3, i], path[4, i]
    half = 0.5 * kk * sig
    ys = pi * (half / pi)
    if ys == 0.0:
        ys = _SINC_EPS
    ssig = sig * (sin(ys) / ys)
    mid = h + half
    dx = x - (path[1, i] + ssig * cos(mid))
    dy = y - (path[2, i] + ssig * sin(mid))
    psi_c = h + kk * sig
    c, sn = cos(psi_c), sin(psi_c)
    if closed:
        j = _segment(path, n, sl)
        psi_l = path[3, j] + path[4, j] * (sl - path[0, j]) + lift
    else:
        psi_l = psi_c
    return (c * dx + sn * dy, -sn * dx + c * dy, ((psi - psi_l - TWO_PI * k0) + pi) - pi, kk)


@jit_kernel
def _guidance(sc, s1, y1, psi_f, kappa, u, v, r):
    """:func:`pfctl.kernel.make_guidance`: ``(sd, r_d, r_dd, e, g, cpf, spf)``."""
    K1, K2, theta_a, eps, gamma = sc[_K1], sc[_K2], sc[_THA], sc[_EPS], sc[_GAM]
    u_d, v_d, sign, beta, V_d = sc[_UD], sc[_VD], sc[_SIGN], sc[_BETA], sc[_VDES]
    dd_num = sign * theta_a * eps
    cpf, spf = cos(psi_f), sin(psi_f)
    sd = K1 * s1 + u_d * cpf - v_d * spf
    ds1 = -sd * (1 - kappa * y1) + u * cpf - v * spf
    dy1 = -kappa * sd * s1 + u * spf + v * cpf
    dpf = r - kappa * sd
    sdd = ds1 * K1 + (-spf * dpf) * u_d - (cpf * dpf) * v_d
    if y1 > 0.0:
        ay, day = y1, dy1
    elif y1 < 0.0:
        ay, day = -y1, -dy1
    else:
        ay, day = 0.0, 0.0 * dy1
    d = ay + eps
    num, dnum = y1 * theta_a, dy1 * theta_a
    a = num / d
    da = (dnum * d - num * day) / d**2
    de = asin(a) * sign - beta
    w = 1.0 - a * a
    dde = da / sqrt(w) * sign
    e, ed = psi_f - de, dpf - dde
    P_, Pd = -kappa * sd, -kappa * sdd
    yd = P_ * s1 + spf * u_d + cpf * v_d
    ydd = (Pd * s1 + P_ * ds1) + (cpf * dpf) * u_d + (-spf * dpf) * v_d
    d2, d2d = d * d, day * d + d * day
    dw = -(da * a + a * da)
    sq = sqrt(w)
    sqd = 0.5 * dw / sq
    Q, Qd = d2 * sq, d2d * sq + d2 * sqd
    g = dd_num / Q
    gd = -dd_num * Qd / Q**2
    ddv, ddd = g * yd, gd * yd + g * ydd
    arg = 0.5 * (psi_f + de) + beta
    argd = 0.5 * (dpf + dde)
    ca, cad = cos(arg), -sin(arg) * argd
    hv, hd = e * 0.5, ed * 0.5
    if abs(hv) < 1e-4:
        fv, df = 1.0 - hv * hv / 6.0, -hv / 3.0 + hv**3 / 30.0
    else:
        sh = sin(hv)
        fv, df = sh / hv, (hv * cos(hv) - sh) / hv**2
    fd = df * hd
    sg, sgd = ca * fv, cad * fv + ca * fd
    G, Gd = y1 * gamma * V_d, dy1 * gamma * V_d
    r_d = kappa * sd + ddv - e * K2 - G * sg
    r_dd = (0.0 * sd + kappa * sdd) + ddd - ed * K2 - (Gd * sg + G * sgd)
    return sd, r_d, r_dd, e, g, cpf, spf


@jit_kernel
def _law(sc, L, s1, y1, u, v, r, r_d, r_dd, e, g, cpf, spf):
    """:func:`pfctl.kernel.make_law`: ``tau_cmd`` (3 floats). ``L`` rows: the gains at the
    two ends ``Ka, Kb``, ``PinvKz``, ``Pinv``, ``Binv``, ``B_u``, ``a0``, ``a1`` (3x3 each,
    row-major); read by index, no temporary (the same expressions, so the same bits)."""
    u_d, v_d, gamma = sc[_UD], sc[_VD], sc[_GAM]
    p_min, p_max, two_mu = sc[_PMIN], sc[_PMAX], sc[_TWOMU]
    z0, z1, z2 = u - u_d, v - v_d, r - r_d
    gy = y1 - e * g / gamma
    L0, L1, L2 = s1 * cpf + gy * spf, -s1 * spf + gy * cpf, e / gamma + 0.0 * s1
    c0 = ((L[2, 0] * z0 + L[2, 1] * z1 + L[2, 2] * z2)
          + (L[3, 0] * L0 + L[3, 1] * L1 + L[3, 2] * L2)) / two_mu
    c1 = ((L[2, 3] * z0 + L[2, 4] * z1 + L[2, 5] * z2)
          + (L[3, 3] * L0 + L[3, 4] * L1 + L[3, 5] * L2)) / two_mu
    c2 = ((L[2, 6] * z0 + L[2, 7] * z1 + L[2, 8] * z2)
          + (L[3, 6] * L0 + L[3, 7] * L1 + L[3, 8] * L2)) / two_mu
    p = p_min if u < p_min else (p_max if u > p_max else u)
    lam = (p - p_min) / (p_max - p_min)
    ml = 1.0 - lam
    if sc[_FF] > 0.0:
        f0 = -((L[6, 0] + p * L[7, 0]) * u_d + (L[6, 1] + p * L[7, 1]) * v_d
               + (L[6, 2] + p * L[7, 2]) * r_d) - c0
        f1 = -((L[6, 3] + p * L[7, 3]) * u_d + (L[6, 4] + p * L[7, 4]) * v_d
               + (L[6, 5] + p * L[7, 5]) * r_d) - c1
        f2 = r_dd - ((L[6, 6] + p * L[7, 6]) * u_d + (L[6, 7] + p * L[7, 7]) * v_d
                     + (L[6, 8] + p * L[7, 8]) * r_d) - c2
        w0, w1, w2 = z0, z1, z2
    else:
        f0, f1, f2 = -c0, -c1, r_dd - c2
        w0, w1, w2 = u, v, r
    uc0 = ((ml * L[0, 0] + lam * L[1, 0]) * w0 + (ml * L[0, 1] + lam * L[1, 1]) * w1
           + (ml * L[0, 2] + lam * L[1, 2]) * w2
           + (L[4, 0] * f0 + L[4, 1] * f1 + L[4, 2] * f2))
    uc1 = ((ml * L[0, 3] + lam * L[1, 3]) * w0 + (ml * L[0, 4] + lam * L[1, 4]) * w1
           + (ml * L[0, 5] + lam * L[1, 5]) * w2
           + (L[4, 3] * f0 + L[4, 4] * f1 + L[4, 5] * f2))
    uc2 = ((ml * L[0, 6] + lam * L[1, 6]) * w0 + (ml * L[0, 7] + lam * L[1, 7]) * w1
           + (ml * L[0, 8] + lam * L[1, 8]) * w2
           + (L[4, 6] * f0 + L[4, 7] * f1 + L[4, 8] * f2))
    return (L[5, 0] * uc0 + L[5, 1] * uc1 + L[5, 2] * uc2,
            L[5, 3] * uc0 + L[5, 4] * uc1 + L[5, 5] * uc2,
            L[5, 6] * uc0 + L[5, 7] * uc1 + L[5, 8] * uc2)


@jit_kernel
def _actuate(sc, Tp, fmax, Tm, GH, ce, free, signT, tc0, tc1, tc2):
    """:func:`pfctl.kernel.make_actuators` without thrust states: ``tau`` (3 floats); a
    binding limit is solved as :meth:`pfctl.allocation.Allocator.solve_box`.

    No temporary inside the box (each thrust is formed where it is summed, in the same
    order as the thrust vector's product); a binding limit goes to :func:`_box`."""
    if sc[_ALLOC] == 0.0:
        if sc[_LIMIT] > 0.0:
            m0, m1, m2 = sc[_TM0], sc[_TM1], sc[_TM2]
            return (-m0 if tc0 < -m0 else (m0 if tc0 > m0 else tc0),
                    -m1 if tc1 < -m1 else (m1 if tc1 > m1 else tc1),
                    -m2 if tc2 < -m2 else (m2 if tc2 > m2 else tc2))
        return tc0, tc1, tc2
    n = fmax.size
    ta0 = ta1 = ta2 = 0.0
    for j in range(n):  # the pseudo-inverse thrusts, summed as long as they fit the box
        fj = Tp[j, 0] * tc0 + Tp[j, 1] * tc1 + Tp[j, 2] * tc2
        if not -fmax[j] <= fj <= fmax[j]:
            break
        ta0 += Tm[0, j] * fj
        ta1 += Tm[1, j] * fj
        ta2 += Tm[2, j] * fj
    else:
        return ta0, ta1, ta2
    return _box(sc, fmax, Tm, GH, ce, free, signT, tc0, tc1, tc2)


@jit_kernel
def _box(sc, fmax, Tm, GH, ce, free, signT, tc0, tc1, tc2):
    """The exact box solution of :func:`_actuate` (a limit binds): the first pattern of
    least KKT violation (the largest violation over the thrusters, NaN counting as the
    largest), and ``tau`` of its clipped thrusts. A pattern's scan stops once its violation
    reaches the best so far: it can no longer be taken (a larger or NaN maximum is not
    ``< best``), so the pattern and the bits are those of the full scan."""
    n = fmax.size
    w0, w1, w2 = tc0 / sc[_TM0], tc1 / sc[_TM1], tc2 / sc[_TM2]
    P = ce.shape[1]
    best, kbest = np.inf, 0
    for k in range(P):
        vmax = -np.inf
        for i in range(n):
            x = (w0 * GH[0, i * P + k] + w1 * GH[1, i * P + k]
                 + w2 * GH[2, i * P + k]) + ce[i, k]
            gi = (w0 * GH[0, (n + i) * P + k] + w1 * GH[1, (n + i) * P + k]
                  + w2 * GH[2, (n + i) * P + k]) + ce[n + i, k]
            vi = abs(x) * free[i, k] - free[i, k] + signT[i, k] * gi
            if vi > vmax or vi != vi:
                vmax = vi
            if not vmax < best:
                break
        if vmax < best:
            best, kbest = vmax, k
    ta0 = ta1 = ta2 = 0.0
    for j in range(n):
        x = (w0 * GH[0, j * P + kbest] + w1 * GH[1, j * P + kbest]
             + w2 * GH[2, j * P + kbest]) + ce[j, kbest]
        fj = (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x)) * fmax[j]
        ta0 += Tm[0, j] * fj
        ta1 += Tm[1, j] * fj
        ta2 += Tm[2, j] * fj
    return ta0, ta1, ta2


@jit_kernel
def _plant(sc, R, u, v, r, ta0, ta1, ta2):
    """:func:`pfctl.kernel.make_plant` for one row's parameters ``R`` (N_ROW,)."""
    if sc[_TRUTH] > 0.0:
        m11, m22, m23 = R[_R_M], R[_R_M + 1], R[_R_M + 2]
        wv = m22 * v + m23 * r
        r0 = ta0 - (-wv * r)
        r1 = ta1 - m11 * u * r
        r2 = ta2 - (wv * u - m11 * u * v)
    else:
        r0, r1, r2 = ta0, ta1, ta2
    d, e, mi = _R_D, _R_E, _R_MINV
    r0 -= ((R[d] + u * R[e]) * u + (R[d + 1] + u * R[e + 1]) * v
           + (R[d + 2] + u * R[e + 2]) * r)
    r1 -= ((R[d + 3] + u * R[e + 3]) * u + (R[d + 4] + u * R[e + 4]) * v
           + (R[d + 5] + u * R[e + 5]) * r)
    r2 -= ((R[d + 6] + u * R[e + 6]) * u + (R[d + 7] + u * R[e + 7]) * v
           + (R[d + 8] + u * R[e + 8]) * r)
    return (R[mi] * r0 + R[mi + 1] * r1 + R[mi + 2] * r2,
            R[mi + 3] * r0 + R[mi + 4] * r1 + R[mi + 5] * r2,
            R[mi + 6] * r0 + R[mi + 7] * r1 + R[mi + 8] * r2)


@jit_kernel(inline=True)
def rhs_y1(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, X, out):
    """``out = dX/dt`` of one row (parameters ``R``) at ``X`` (7,): :func:`pfctl.kernel.make_rhs`
    (a non-finite state gives non-finite rates, as the reference's). Returns the cross-track
    error ``y1`` [m] at ``X`` (it does not depend on the heading branch ``k0``: the event
    function's, :func:`events_y1`)."""
    x, y, psi, u, v, r, s = X[0], X[1], X[2], X[3], X[4], X[5], X[6]
    s1, y1, psi_f, kappa = _errors(path, sc, R[_R_K0], x, y, psi, s)
    sd, r_d, r_dd, e, g, cpf, spf = _guidance(sc, s1, y1, psi_f, kappa, u, v, r)
    tc0, tc1, tc2 = _law(sc, L, s1, y1, u, v, r, r_d, r_dd, e, g, cpf, spf)
    ta0, ta1, ta2 = _actuate(sc, Tp, fmax, Tm, GH, ce, free, signT, tc0, tc1, tc2)
    nd0, nd1, nd2 = _plant(sc, R, u, v, r, ta0, ta1, ta2)
    cp, sp = cos(psi), sin(psi)
    length = sc[_LEN]
    if sc[_CLOSED] == 0.0 and ((s >= length and sd > 0) or (s <= 0 and sd < 0)):
        sd = 0.0
    out[0] = cp * u - sp * v + R[_R_C]
    out[1] = sp * u + cp * v + R[_R_C + 1]
    out[2] = r
    out[3] = nd0
    out[4] = nd1
    out[5] = nd2
    out[6] = sd
    return y1


@jit
def rhs_into(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, X, out):
    """``out = dX/dt`` of one row (parameters ``R``) at ``X`` (7,): :func:`rhs_y1` without
    its return value."""
    rhs_y1(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, X, out)


@jit_kernel
def rhs_many(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, Xs, out):
    """:func:`rhs_into` for every state of ``Xs`` (m, 7) into ``out`` (m, 7): the kernel's
    cost per evaluation without an integrator around it (``make bench``)."""
    for i in range(Xs.shape[0]):
        rhs_y1(path, sc, L, Tp, fmax, Tm, GH, ce, free, signT, R, Xs[i], out[i])


@jit_kernel(inline=True)
def events_y1(sc, y1, X, g):
    """:meth:`pfctl.closedloop.ClosedLoop.events` of one state ``X`` whose cross-track error
    ``y1`` is known, into ``g`` (4,): |y1| and speed limits, finiteness, and (open path)
    its end; ``g[3] = 1`` on a closed path."""
    g[0] = sc[_MAXCT] - abs(y1)
    a, b, c = abs(X[3]), abs(X[4]), abs(X[5] * sc[_VLEN])
    m = a if a > b or a != a else b
    m = m if m > c or m != m else c
    g[1] = sc[_MAXSP] - m
    fin = True
    for i in range(X.size):
        if not isfinite(X[i]):
            fin = False
    g[2] = 1.0 if fin else -1.0
    g[3] = (sc[_LEN] - X[6] - 1e-6) if sc[_CLOSED] == 0.0 else 1.0


@jit_kernel
def events_into(path, sc, X, g):
    """:func:`events_y1` of one state, its ``y1`` computed here."""
    events_y1(sc, _errors(path, sc, 0.0, X[0], X[1], X[2], X[6])[1], X, g)


def trivial_pack():
    """The arguments of :func:`pack` for a trivial loop (one segment, no allocator), for
    loading the compiled functions with the types a real call has."""
    sc = np.zeros(N_SC)
    sc[[_LEN, _CLOSED, _PMAX, _TWOMU, _EPS, _GAM, _TM0, _TM1, _TM2]] = 1.0
    al = (np.zeros((1, 3)), np.ones(1), np.zeros((3, 1)), _ro(np.zeros((3, 2))),
          _ro(np.zeros((2, 1))), _ro(np.zeros((1, 1))), _ro(np.zeros((1, 1))))
    return (np.zeros((5, 1)), sc, np.zeros((8, 9)), *al, np.zeros((1, N_ROW)))


def set_limits(sc, max_cross_track: float, max_speed: float) -> None:
    """Put the event limits |y1| [m] and speed [m/s] into a packed ``sc``."""
    sc[_MAXCT], sc[_MAXSP] = max_cross_track, max_speed
