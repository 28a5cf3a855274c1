"""Thruster lag in the certificate: the largest certified time constant ``T_lag_max``.

The propellers follow ``n_dot = (n_cmd - n)/T`` and deliver ``f = K |n| n`` (docs/theory.md
sec. 2.3). At an operating shaft speed ``n0 != 0``, ``df/dt = 2 K |n| n_dot`` and
``f_cmd - f = 2 K |n0| (n_cmd - n) + O(dn^2)`` give ``df/dt = (f_cmd - f)/T`` to first order:
the same first-order lag on the thrust for every ``n0 != 0`` (``2 K |n0|`` cancels), and
through the unsaturated allocation (``f_cmd = T^+ tau_cmd``, ``T T^+ = I``) with a common
``T`` on the generalized force: ``tau_dot = (tau_cmd - tau)/T`` (sec. 6.9).

Two certificates, as for sampled data (:mod:`pfctl.design.sampled`, sec. 10.3/10.4):

- the *velocity-error loop with the lag*, ``z' = A(p) z + B w``, ``w' = (K(p) z - w)/T``
  (``w`` the applied design input), is affine in ``p`` for fixed ``T``; a common Lyapunov
  matrix ``X`` at the vertices of the parameter box (an LMI, picos + CVXOPT, rechecked
  without the solver) certifies it on the whole range and under any variation of ``p``;
- the *whole loop with the lag*, linearized at the path for each curvature of the path:
  spectral abscissa below zero is local exponential stability.

``T_lag_max = min(T_vel, T_loc)``, each the end of an interval of time constants on which
its margin is positive (the searches of :mod:`pfctl.design.scan`, sec. 10.5). No I/O. SI
units: time constants [s], decay rates [1/s].
"""

from __future__ import annotations

import numpy as np

from . import lyap, sampled, scan
from .polytope import distinct, sym

LAG_DECAY = 1e-4
"""Decay rate [1/s] the LMI asks of the common Lyapunov function (rechecked: any positive
rate certifies)."""
ZERO_THRUST = 1e-6
"""``|f0| / f_max`` below which a thruster counts as idle on the path: the thrust curve
``K |n| n`` is flat at ``n = 0`` and the linearization of sec. 6.9 does not exist."""
T_LO, T_HI, RTOL = 1e-2, 1e3, 1e-3
"""Scan range [s] and relative width of the bracket of :func:`t_max`."""


def augmented(A, B, K, T: float) -> np.ndarray:
    """``[[A, B], [K/T, -I/T]]``: the loop ``z' = A z + B w``, ``w' = (K z - w)/T`` in
    ``(z, w)`` (stacks broadcast; ``A`` (..., n, n), ``B`` (..., n, r), ``K`` (..., r, n))."""
    A, B, K = (np.asarray(a, float) for a in (A, B, K))
    n, r = B.shape[-2:]
    lead = np.broadcast_shapes(A.shape[:-2], B.shape[:-2], K.shape[:-2])
    out = np.zeros(lead + (n + r, n + r))
    out[..., :n, :n] = A
    out[..., :n, n:] = B
    out[..., n:, :n] = K / T
    out[..., n:, n:] = -np.eye(r) / T
    return out


def vertex_models(design, vessel) -> sampled.Models:
    """The scaled ``(A_s, B_s, K_s)`` at the two ends of ``p`` for every ``q`` corner
    (:func:`pfctl.design.sampled.models` on two points), and at the middle."""
    return sampled.models(design, vessel, 2)


def vertex_matrices(mo: sampled.Models, T: float) -> list[np.ndarray]:
    """The augmented velocity loops at every vertex (scaled coordinates)."""
    return [M for A, B, K in mo.lines for M in augmented(A, B, K, T)]


def velocity_margin(mo: sampled.Models, T: float, X: np.ndarray) -> float:
    """Certified decay rate of ``(z, w)^T X (z, w)`` [1/s]: the smallest over the vertices
    of ``-lambda_max(X^-1/2 (Acl^T X + X Acl) X^-1/2) / 2``. ``Acl`` is affine in ``p``
    (and in every ``q`` in ``D``), so the vertices bound the whole box; positive: the
    velocity-error loop with the lag is exponentially stable for any ``p(t)`` in range."""
    X = sym(np.asarray(X, float))
    if not np.isfinite(X).all():  # eigh would raise
        return float("-inf")
    w, U = np.linalg.eigh(X)
    if not np.all(np.isfinite(w)) or w.min() <= 0:
        return float("-inf")
    Xhi = U @ np.diag(1.0 / np.sqrt(w)) @ U.T
    S = np.stack([Xhi @ (M.T @ X + X @ M) @ Xhi for M in vertex_matrices(mo, T)])
    return float(np.min(-np.linalg.eigvalsh(sym(S))[:, -1] / 2.0))


def center_X(mo: sampled.Models, T: float) -> np.ndarray | None:
    """Solver-free candidate: ``Acl_c^T X + X Acl_c = -I`` at the middle of the range."""
    Am, Bm, Km = mo.mid
    Ac = augmented(Am, Bm, Km, T)
    if np.linalg.eigvals(Ac).real.max() >= 0:
        return None
    return sym(lyap.continuous(Ac.T, -np.eye(Ac.shape[0])))


def velocity_certificate(mo: sampled.Models, T: float, solver: bool = True):
    """``(margin, X)``: the best of the LMI's ``X`` (``solver``) and :func:`center_X`,
    each rechecked by :func:`velocity_margin` [1/s]; ``(-inf, None)`` if neither exists."""
    cands = []
    if solver:
        from .lmi_direct import solve_common_lyapunov

        _, X, _ = solve_common_lyapunov(vertex_matrices(mo, T), LAG_DECAY)
        if X is not None:
            cands.append(X)
    Xc = center_X(mo, T)
    if Xc is not None:
        cands.append(Xc)
    best = (float("-inf"), None)
    for X in cands:
        m = velocity_margin(mo, T, X)
        if m > best[0]:
            best = (m, X)
    return best


def local_matrix(lin: tuple, T: float) -> np.ndarray:
    """The whole loop with the lag, linearized at the path: state ``(x, w)``,
    ``x = (s1, y1, psi_F, nu)``, from :func:`pfctl.design.sampled.local_linearization`'s
    ``(A_c, B_u, C_u, B_s, C_s)`` with the target speed computed continuously:
    ``[[A_c + B_s C_s, B_u], [C_u/T, -I/T]]``."""
    Ac, Bu, Cu, Bs, Cs = lin
    return augmented(Ac + Bs @ Cs, Bu, Cu, T)


def local_abscissa(lins, T: float) -> float:
    """Largest real part of the eigenvalues of :func:`local_matrix` over the curvatures
    [1/s] (negative: locally exponentially stable at the path)."""
    return float(max(np.linalg.eigvals(local_matrix(li, T)).real.max() for li in lins))


def operating_thrust(design, vessel, kin, kappas) -> dict:
    """Thrusts on the path, ``f0 = T^+ tau0`` with ``tau0`` the law's force at the path
    point of each curvature: the smallest ``|f0| / f_max`` (0: a thruster idles, the
    linearization does not exist there) and whether ``f0`` is inside the limits."""
    thr = vessel.thrusters
    Tp = np.linalg.pinv(thr.T)
    fr, inside, per = [], True, []
    beta = float(np.arctan2(kin.v_d, kin.u_d))
    Vd = float(np.hypot(kin.u_d, kin.v_d))
    for kappa in distinct(kappas):
        x0 = np.array([0.0, 0.0, -beta, kin.u_d, kin.v_d, kappa * Vd])
        u0 = sampled.local_law(design, vessel, kin, x0, float(kappa))[:3]
        f0 = Tp @ (vessel.B_u @ u0)
        ratio = np.abs(f0) / thr.f_max
        inside = inside and bool(np.all(ratio < 1.0))
        fr.append(float(ratio.min()))
        per.append([float(kappa), float(ratio.min()), int(np.argmin(ratio))])
    return dict(min_fraction=float(min(fr)) if fr else float("nan"), inside=inside,
                per_curvature=per)


def t_max(design, vessel, kin=None, kappas=(), solver: bool = True,
          T_unstable: float | None = None) -> dict:
    """Largest certified common time constant [s]: ``velocity`` (LMI, rechecked),
    ``local`` (spectral abscissa of the whole loop at the path; ``inf`` without ``kin``)
    and ``T_lag_max``, their minimum. With the solver, ``velocity`` comes from
    :func:`velocity_t_max` below the frozen-``p`` loss of stability ``T_unstable``
    (:func:`unstable_velocity`, computed here if not given); without, the scan of
    :func:`pfctl.design.scan.first_failure` on the solver-free centre matrix."""
    mo = vertex_models(design, vessel)
    if solver:
        T_up = unstable_velocity(design, vessel) if T_unstable is None else T_unstable
        vel = velocity_t_max(mo, T_up)
    else:
        vel = scan.first_failure(lambda T: velocity_certificate(mo, T, False)[0],
                                 T_LO, T_HI, RTOL)
    loc = float("inf")
    if kin is not None and len(kappas):
        lins = sampled.local_models(design, vessel, kin, kappas)
        loc = scan.first_failure(lambda T: -local_abscissa(lins, T), T_LO, T_HI, RTOL,
                                 start=vel if vel > 0 else None)
    return dict(velocity=float(vel), local=float(loc), T_lag_max=float(min(vel, loc)))


DOWN = 0.9
"""Smallest factor of one step down from ``T_unstable`` towards the LMI's boundary."""
MAX_MARGIN_SOLVES = 12
"""Most margin solves of :func:`velocity_t_max` before it falls back to the scan."""


def velocity_t_max(mo: sampled.Models, T_up: float) -> float:
    """``T_vel`` [s]: the LMI of :func:`velocity_certificate` is feasible (and rechecked)
    there and its boundary lies within ``RTOL`` above, found by root finding on the LMI's
    margin (:func:`pfctl.design.lmi.common_lyapunov_margin`, continuous in ``T`` and
    negative where no common ``X`` with the decay exists) instead of a scan of
    feasibility solves.

    ``T_up`` is a period at which some frozen ``p`` loop of the lines is unstable
    (:func:`unstable_velocity`): no common ``X`` exists there (it would be a Lyapunov
    function of every frozen loop), so the boundary is below it; the margin is evaluated
    just above it (``1 + 2 RTOL``, it must fail) and just below. Then secant steps on
    the two latest failing periods (the margin is smooth on each side of the boundary,
    with a kink at it, where ``X`` leaves its lower bound; on the passing side when
    there are no two failing ones), each aimed ``0.45 RTOL`` below the estimated root,
    and a probe ``0.9 RTOL`` above every passing period, until a passing and a failing
    period are within ``RTOL``. The passing end is confirmed without a further solve by
    :func:`velocity_margin` on the ``X`` of its own margin solve (``I <= X`` with the
    vertex decay LMIs ``<= -s I``, ``s > 0``: a feasible point of the LMI of
    :func:`velocity_certificate`), else by :func:`velocity_certificate` itself (stepping
    down by ``RTOL`` at most three times if the solve there fails). If a margin solve
    fails or :data:`MAX_MARGIN_SOLVES` do not close the bracket (never seen), the scan of
    :func:`pfctl.design.scan.first_failure` on :func:`velocity_certificate` decides,
    as before. paper_circle: 4 margin solves and a solver-free recheck instead of 34
    solves.
    """
    from .lmi_direct import common_lyapunov_margin

    def fallback():  # the scan on velocity_certificate
        return scan.first_failure(lambda T: velocity_certificate(mo, T)[0], T_LO, T_HI,
                                  RTOL)

    Xs: dict = {}  # the margin solves' X, by period

    def g(T):
        _, s, Xs[T], _ = common_lyapunov_margin(vertex_matrices(mo, T), LAG_DECAY)
        return None if s is None else float(s)

    if not (np.isfinite(T_up) and T_LO < T_up < T_HI):
        return fallback()
    hi = T_up * (1 + 2 * RTOL)
    fails: list = [(hi, g(hi))]
    if fails[0][1] is None or fails[0][1] > 0:
        return fallback()
    passes: list = []
    lo = None

    def zero(p, q):  # the root of the line through two (T, s) points, or None
        (t1, s1), (t2, s2) = p, q
        return t2 - s2 * (t2 - t1) / (s2 - s1) if s2 != s1 else None

    t = T_up * (1 - 2 * RTOL)
    for _ in range(MAX_MARGIN_SOLVES):
        v = g(t)
        if v is None:
            return fallback()
        if v > 0:
            lo = t
            passes.append((t, v))
            if hi - lo <= RTOL * lo:
                break
            if len(passes) == 1:
                t = min(lo * (1 + 0.9 * RTOL), 0.5 * (lo + hi))  # the probe above it
                continue
        else:
            hi = t
            fails.append((t, v))
            if lo is not None and hi - lo <= RTOL * lo:
                break
        # the margin is smooth on each side of the boundary and has a kink there (X
        # leaves its lower bound I): extrapolate on one side, the passing one first
        r = zero(*passes[-2:]) if len(passes) > 1 else None
        if r is None and len(fails) > 1:
            r = zero(*fails[-2:])
        if r is None or not np.isfinite(r):
            t = hi * DOWN if lo is None else 0.5 * (lo + hi)
            continue
        t = min(r * (1 - 0.45 * RTOL), hi * (1 - 0.5 * RTOL))
        t = max(t, hi * DOWN if lo is None else lo * (1 + 0.9 * RTOL))
        if lo is not None and t >= hi:
            t = 0.5 * (lo + hi)
    else:
        return fallback()
    T = lo
    if Xs.get(T) is not None and velocity_margin(mo, T, Xs[T]) > 0:
        return float(T)  # the margin solve's own X, rechecked: no further solve
    for _ in range(4):
        if velocity_certificate(mo, T)[0] > 0:
            return float(T)
        T *= 1 - RTOL
    return fallback()


def unstable_velocity(design, vessel, n_grid: int = 201, T_hi: float = T_HI) -> float:
    """Smallest ``T`` [s] at which the frozen-``p`` augmented velocity loop has an
    eigenvalue with non-negative real part somewhere on an ``n_grid``-point ``p`` grid
    (every ``q`` corner): the loss of stability the certificate is compared with."""
    mo = sampled.models(design, vessel, n_grid)

    def margin(T, step=1):
        return -max(float(np.linalg.eigvals(augmented(A[::step], B[::step], K[::step],
                                                      T)).real.max())
                    for A, B, K in mo.lines)

    # the search starts at the ladder period below the crossing of every 10th point
    # (a subset of the grid: at or above the whole grid's crossing)
    start = scan.first_failure(lambda T: margin(T, 10), T_LO, T_hi, 1.0)
    return scan.first_failure(margin, T_LO, T_hi, RTOL, start=start)


def recheck(design, vessel, T: float, kin=None, kappas=(), X=None) -> dict:
    """Solver-free recheck at time constant ``T`` [s]: the velocity-loop decay margin with
    the given ``X`` (the design's) or :func:`center_X`, whichever is larger [1/s], and the
    whole loop's spectral abscissa at the path [1/s] (``-inf`` without ``kin``)."""
    mo = vertex_models(design, vessel)
    m = float("-inf")
    N = mo.mid[0].shape[-1] + mo.mid[1].shape[-1]
    for cand in (X, center_X(mo, T)):
        if cand is not None and np.shape(cand) == (N, N):
            m = max(m, velocity_margin(mo, T, np.asarray(cand, float)))
    ab = float("-inf")
    if kin is not None and len(kappas):
        ab = local_abscissa(sampled.local_models(design, vessel, kin, kappas), T)
    return dict(margin_velocity=m, abscissa_local=ab)


def summary(design, vessel, kin, kappas, time_constant: float = 0.0) -> dict:
    """What ``design`` records (``lag_*`` attributes of design.h5) [s, 1/s, -].

    ``T_lag_max`` and its ``_velocity``, ``_local`` parts, ``T_unstable_velocity``, the
    smallest operating thrust fraction on the path, and at the configured common time
    constant (> 0) the rechecked margins and the LMI's ``X`` (``lag_X``, scaled
    coordinates ``(P^1/2 z, N^-1 w)``). ``kin`` None: the velocity loop only.
    """
    T_unst = unstable_velocity(design, vessel)
    r = t_max(design, vessel, kin, kappas, T_unstable=T_unst)
    out: dict = {"lag_T_max": r["T_lag_max"], "lag_T_max_velocity": r["velocity"],
                 "lag_T_max_local": r["local"], "lag_T_unstable_velocity": T_unst}
    if kin is not None and len(kappas) and vessel.thrusters is not None:
        op = operating_thrust(design, vessel, kin, kappas)
        out["lag_min_thrust_fraction"] = op["min_fraction"]
        out["lag_path_thrust_inside"] = op["inside"]
    T = float(time_constant)
    out["lag_time_constant"] = T
    if T > 0:
        mo = vertex_models(design, vessel)
        m, X = velocity_certificate(mo, T)
        out["lag_margin_velocity"] = m
        if X is not None:
            out["lag_X"] = np.asarray(X, float).tolist()
        if kin is not None and len(kappas):
            out["lag_abscissa_local"] = local_abscissa(
                sampled.local_models(design, vessel, kin, kappas), T)
    return out
