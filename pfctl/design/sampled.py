"""Certificates of the sampled-data loop: zero-order hold plus delay (numpy/scipy).

The controller samples ``eta, nu, s`` at ``t_k = k T``, computes ``u_k`` with the law and
holds it from ``t_k + d`` until the next update is applied (``d`` the delay). The linear
part of the velocity-error loop is ``z' = A(p) z + B u``, ``u_k = K(p) z_k`` (the
feedforward and coupling terms enter as a bounded input, docs/theory.md sec. 10.2). Its
exact discretization over one period, with the held inputs still in flight appended to the
state, is ``xi_{k+1} = Psi(p, T, d) xi_k``. The certificate is a common quadratic
Lyapunov function ``xi^T X xi`` with

    Psi(p)^T X Psi(p) <= rho^2 X,   rho < 1,   for every p in [p_min, p_max]

(``X`` from the discrete Lyapunov equation at the middle of the range, no SDP solver),
checked on a grid in ``p`` and covered between grid points by a rigorous bound on
``|X^1/2 dPsi/dp X^-1/2|`` (docs/theory.md sec. 10.3).

The kinematic stage sees held inputs too (the target speed and ``phi``, ``phi_dot``,
``L`` inside the held force): ``local_loop`` linearizes the whole sampled loop at the path,
an equilibrium for every ``T`` and delay, and its spectral radius below one gives local
exponential stability (sec. 10.4). ``recheck_T`` returns the smaller margin of the two;
``t_max`` the largest period with positive margins, ``T_max = min(T_vel, T_loc)``.

No I/O. All inputs in SI: periods and delays [s], ``p`` [m/s].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import lyap
from .gridnorms import COARSE_STEP, line_maxima, norm2
from .hold import EIG_COND_MAX, hold_blocks, hold_factory  # noqa: F401 - re-exported
from .polytope import distinct, interpolate_W, sym
from .scan import first_failure

GRID_POINTS = 1001
"""Default number of ``p`` values per ``q`` corner (the same as ``verify.grid_points``)."""


def split_delay(T: float, delay: float) -> tuple[int, float]:
    """``delay = m T + frac`` with integer ``m >= 0`` and ``0 <= frac < T`` [s].

    A delay within 1e-9 T of a multiple of ``T`` counts as that multiple.
    """
    if not T > 0:
        raise ValueError(f"sample time {T!r} s: expected > 0")
    if not delay >= 0:
        raise ValueError(f"delay {delay!r} s: expected >= 0")
    m = int(np.floor(delay / T + 1e-9))
    frac = delay - m * T
    if frac < 1e-9 * T:
        frac = 0.0
    return m, frac


def n_history(T: float, delay: float) -> int:
    """Number of past inputs in the augmented state: ``m`` or ``m + 1`` (fractional)."""
    m, frac = split_delay(T, delay)
    return m + (1 if frac > 0 else 0)


def loop_matrix(A, B, K, T: float, delay: float, B0=None, K0=None,
                hold=None) -> np.ndarray:
    """The one-period map of ``xi_k = (z_k, u_{k-1}, ..., u_{k-n})``.

    During ``[t_k, t_k + frac)`` the plant sees ``u_{k-m-1}``, during
    ``[t_k + frac, t_{k+1})`` it sees ``u_{k-m}``, with ``u_j = K z_j``. ``A`` (..., n, n),
    ``B`` (..., n, r), ``K`` (..., r, n), leading axes broadcast (one map per row).
    Optional ``B0`` (..., n, r0), ``K0`` (..., r0, n): a second input ``w_k = K0 z_k`` held
    over ``[t_k, t_{k+1})`` without delay (the target speed, which the runtime
    integrates itself). ``hold``: :func:`hold_factory` of ``(A, B)`` when already built
    (it does not depend on ``T``; :class:`Models` keeps one per line). Returns
    (..., n + r n_history, n + r n_history).
    """
    A, B, K = (np.asarray(a, float) for a in (A, B, K))
    n3, r = B.shape[-2:]
    m, frac = split_delay(T, delay)
    nh = m + (1 if frac > 0 else 0)
    N = n3 + r * nh
    lead = np.broadcast_shapes(A.shape[:-2], B.shape[:-2], K.shape[:-2])
    Psi = np.zeros(lead + (N, N))

    def col(j):  # columns of u_{k-j} in xi (j >= 1)
        return slice(n3 + r * (j - 1), n3 + r * j)

    if B0 is None:
        hold = hold_factory(A, B) if hold is None else hold
        Phi2, Gam2 = hold(T - frac)
    else:  # the second input's Gamma over T from the same eigendecomposition (a Van
        # Loan expm of one 7x7 matrix cost 10 ms, the whole factory 0.3 ms)
        B0 = np.asarray(B0, float)
        lb = np.broadcast_shapes(B.shape[:-2], B0.shape[:-2])
        hold = hold_factory(A, np.concatenate([np.broadcast_to(B, lb + B.shape[-2:]),
                                               np.broadcast_to(B0, lb + B0.shape[-2:])],
                                              axis=-1))
        Phi2, GamBB = hold(T - frac)
        Gam2, Gam0 = GamBB[..., :r], (GamBB if frac == 0 else hold(T)[1])[..., r:]
    if frac > 0:
        Phi1, Gam1 = hold(frac)
        Gam1 = Gam1[..., :r]
        Psi[..., :n3, :n3] = Phi2 @ Phi1
        Psi[..., :n3, col(m + 1)] = Phi2 @ Gam1
    else:
        Psi[..., :n3, :n3] = Phi2
    if m == 0:
        Psi[..., :n3, :n3] += Gam2 @ K
    else:
        Psi[..., :n3, col(m)] += Gam2
    if B0 is not None:
        Psi[..., :n3, :n3] += Gam0 @ K0
    if nh:
        Psi[..., n3:n3 + r, :n3] = K  # u_k becomes u_{(k+1)-1}
        for j in range(1, nh):
            Psi[..., col(j + 1), col(j)] = np.eye(r)
    return Psi


@dataclass(frozen=True)
class SampledCertificate:
    """Result of one check at ``(T, delay)``; ``margin > 0`` certifies it."""

    T: float
    delay: float
    margin: float
    """``1 - rho_bound``: positive iff certified [-]."""
    rho_grid: float
    """Largest ``|X^1/2 Psi X^-1/2|`` on the grid."""
    rho_bound: float
    """Upper bound on the interval, grid plus the derivative cover."""
    spectral_radius: float
    """Largest spectral radius of ``Psi`` on the grid (a lower bound of ``rho``)."""
    worst_p: float
    n_history: int
    X: np.ndarray
    """The Lyapunov matrix in the scaled coordinates ``(P^1/2 z, N^-1 u...)``."""


def _lines(design, vessel, n_grid: int):
    """Parameter lines: for each ``q`` corner the rows ``[p, q]`` on an even ``p`` grid."""
    vert = np.asarray(design.vertices, float)
    p_min, p_max = design.p_range
    # the distinct q corners in lexicographic order (np.unique(axis=0) without numpy.ma)
    qs = np.array(sorted(set(map(tuple, vert[:, 1:].tolist())))) if vert.shape[1] > 1 \
        else np.zeros((1, 0))
    p = np.linspace(p_min, p_max, n_grid)
    return p, [np.column_stack([p, np.broadcast_to(q, (n_grid, q.size))]) for q in qs]


def _scalings(design, vessel):
    """``Sz = P^1/2`` (state) and ``Nu = N`` (input capacity) for the scaled coordinates."""
    w, U = np.linalg.eigh(sym(design.P))
    Sz = U @ np.diag(np.sqrt(w)) @ U.T
    Szi = U @ np.diag(1.0 / np.sqrt(w)) @ U.T
    N = np.diag(np.abs(np.linalg.inv(vessel.B_u)) @ vessel.tau_max)
    return Sz, Szi, N


def _scaled_models(design, vessel, theta):
    """Scaled ``A_s = Sz A Sz^-1``, ``B_s = Sz B N``, ``K_s = N^-1 K Sz^-1`` on rows theta."""
    Sz, Szi, N = _scalings(design, vessel)
    p_min, p_max = design.p_range
    A = vessel.A_at(theta)
    B = vessel.B_at(theta)
    K = interpolate_W(design.W_ends(), theta[:, 0], p_min, p_max) @ design.P
    Ni = np.linalg.inv(N)
    return Sz @ A @ Szi, Sz @ B @ N, Ni @ K @ Szi


def derivative_norms(As, Bs, Ks) -> tuple:
    """The norms :func:`_derivative_bound` needs, which do not depend on ``T``: per grid
    interval the larger ``|A|_2`` of its ends, ``|A_{i+1} - A_i|_2``, the largest
    ``|B|_2``, the larger ``|K|_2`` and ``|K_{i+1} - K_i|_2`` (computed once per
    :class:`Models`)."""
    an, kn = norm2(As), norm2(Ks)
    return (np.maximum(an[:-1], an[1:]), norm2(As[1:] - As[:-1]),
            np.maximum.reduce(norm2(Bs)), np.maximum(kn[:-1], kn[1:]),
            norm2(Ks[1:] - Ks[:-1]))


def _derivative_bound(As, Bs, Ks, T, delay, norms: tuple | None = None):
    """Upper bound of ``h |dPsi_z/dp|_2`` on each grid interval of width ``h`` (scaled).

    ``Psi_z`` is the first block row of ``Psi`` (the ``z`` update, not affine in ``p``);
    the other rows (``u_k = K z_k`` and the shift of the held inputs) are exactly affine
    in ``p`` and are covered by convexity in :func:`check`.

    ``A`` and ``K`` are affine in ``p`` on each interval (``D`` affine in ``p``, ``W``
    interpolated linearly) and ``B`` does not depend on ``p``, so ``h A'`` and ``h K'`` are
    the differences between the ends. With ``a`` the largest ``|A|_2`` on the interval
    (the norm of an affine matrix is convex, so it is at an end) and ``b = |B|_2``:
    ``|e^{A t}| <= e^{a t}``, ``|d/dp e^{A t}| <= t |A'| e^{a t}`` (from
    ``d e^{At}/dp = int_0^t e^{A(t-s)} A' e^{As} ds``), ``|Gamma(t)| <= t b e^{a t}`` and
    ``|dGamma/dp| <= t^2/2 |A'| b e^{a t}``. The block norms of ``dPsi/dp`` are combined by
    ``|[M_ij]|_2 <= |[|M_ij|_2]|_2``.
    """
    m, frac = split_delay(T, delay)
    nh = m + (1 if frac > 0 else 0)
    a, a1, b, k, k1 = derivative_norms(As, Bs, Ks) if norms is None else norms

    def pieces(t):  # |Phi|, |dPhi|, |Gamma|, |dGamma| for a hold of length t
        e = np.exp(a * t)
        return e, t * a1 * e, t * b * e, 0.5 * t * t * a1 * b * e

    P2, dP2, G2, dG2 = pieces(T - frac)
    rows = np.zeros((a.size, 1 + nh, 1 + nh))
    if frac > 0:
        P1, dP1, G1, dG1 = pieces(frac)
        rows[:, 0, 0] = dP2 * P1 + P2 * dP1
        rows[:, 0, m + 1] = dP2 * G1 + P2 * dG1
    else:
        rows[:, 0, 0] = dP2
    if m == 0:
        rows[:, 0, 0] += dG2 * k + G2 * k1
    else:
        rows[:, 0, m] += dG2
    return norm2(rows)


@dataclass(frozen=True)
class Models:
    """The scaled velocity-loop models on the ``p`` grid, computed once per design (they
    do not depend on ``T`` or the delay): ``lines`` one ``(A_s, B_s, K_s)`` triple of
    stacks (n_grid, ., .) per ``q`` corner, ``mid`` the triple at the middle of the range
    (first corner), ``p`` the grid [m/s]."""

    p: np.ndarray
    lines: tuple
    mid: tuple
    norms: tuple = ()
    """Per line, :func:`derivative_norms` (empty: computed per check)."""
    holds: tuple = ()
    """Per line and then the middle, :func:`hold_factory` of ``(A_s, B_s)`` (empty: built
    per check)."""


def models(design, vessel, n_grid: int = GRID_POINTS) -> Models:
    """:class:`Models` of ``design`` on ``n_grid`` points per ``q`` corner."""
    p, lines = _lines(design, vessel, n_grid)
    mid = np.array([[0.5 * (p[0] + p[-1]), *lines[0][0, 1:]]])
    mats = tuple(_scaled_models(design, vessel, th) for th in lines)
    mid_m = tuple(a[0] for a in _scaled_models(design, vessel, mid))
    return Models(p, mats, mid_m,
                  tuple(derivative_norms(*li) for li in mats) if p.size > 1 else (),
                  tuple(hold_factory(A, B) for A, B, _ in mats + (mid_m,)))


def center_matrix(mo: Models, T: float, delay: float) -> tuple[np.ndarray, float]:
    """``(Psi_c, radius)``: ``Psi`` at the middle of the range (first ``q`` corner), on
    which :func:`check` solves for ``X``, and its spectral radius (one small eigenvalue
    problem)."""
    Am, Bm, Km = mo.mid
    Psi_c = loop_matrix(Am, Bm, Km, T, delay, hold=mo.holds[-1] if mo.holds else None)
    return Psi_c, float(max(abs(np.linalg.eigvals(Psi_c))))


def center_radius(mo: Models, T: float, delay: float) -> float:
    """Spectral radius of ``Psi`` at the middle of the range (:func:`center_matrix`).
    :func:`check` needs it below one (else its margin is ``-inf``), so its crossing is an
    upper end of the velocity loop's ``T_max``."""
    return center_matrix(mo, T, delay)[1]


def check(design, vessel, T: float, delay: float = 0.0, n_grid: int = GRID_POINTS,
          prepared: Models | None = None, spectral: bool = True,
          every_norm: bool = False) -> SampledCertificate:
    """Check the sampled-data certificate at period ``T`` [s] and delay [s].

    ``X`` solves ``Psi_c^T X Psi_c - X = -I`` at the middle of the ``p`` range (first
    ``q`` corner); then ``rho(p) = |X^1/2 Psi(p) X^-1/2|_2`` on the grid, for every
    ``q`` corner. On each interval ``[p_i, p_i + h]`` write ``Psi(p) = Psi_z(p_i) +
    Psi_u(p) + (Psi_z(p) - Psi_z(p_i))``: the first two terms are affine in ``p``, so their
    weighted norm is at most ``r_i = max(rho_i, |X^1/2 (Psi_z(p_i) + Psi_u(p_i+1))
    X^-1/2|)``, and the last is at most ``c(X) (p - p_i) Lambda_i``, ``c(X) =
    sqrt(cond X)``, ``Lambda_i`` from :func:`_derivative_bound`. Anchoring at both ends,
    ``rho(p) <= (r_i + r'_i + c(X) h Lambda_i)/2`` on the interval. ``prepared``: the
    :func:`models` of ``design`` (reused by :func:`t_max` across periods; else built
    here on ``n_grid`` points). ``spectral`` False: the spectral radius (a report, not
    part of the margin) is not computed (``nan``; :func:`t_max` needs the margin only).
    The maxima over the grid come from :func:`pfctl.design.gridnorms.line_maxima`
    (exact norms only where an upper bound reaches the maximum; the same floats);
    ``every_norm`` True computes every norm instead (the reference, for the tests).
    A grid maximum that is not finite (a ``nan`` or ``inf`` norm) certifies nothing: the
    margin is ``-inf`` and ``rho_bound`` ``inf``.
    """
    mo = prepared if prepared is not None else models(design, vessel, n_grid)
    p = mo.p
    hold = mo.holds or (None,) * (len(mo.lines) + 1)
    Psi_c, radius = center_matrix(mo, T, delay)
    nh = n_history(T, delay)
    if not radius < 1:
        return SampledCertificate(T, delay, -np.inf, np.inf, np.inf, np.inf,
                                  float(0.5 * (p[0] + p[-1])), nh,
                                  np.full(Psi_c.shape, np.nan))
    X = sym(lyap.discrete(Psi_c.T, np.eye(Psi_c.shape[0])))
    w, U = np.linalg.eigh(X)
    if w.min() <= 0:
        raise ArithmeticError("discrete Lyapunov solution not positive definite")
    Xh, Xhi = U @ np.diag(np.sqrt(w)) @ U.T, U @ np.diag(1.0 / np.sqrt(w)) @ U.T
    cX = float(np.sqrt(w.max() / w.min()))
    rho_grid, rho_bound, sr, worst = 0.0, 0.0, 0.0, float(p[0])
    if not spectral:
        sr = float("nan")
    for i, (As, Bs, Ks) in enumerate(mo.lines):
        Psis = loop_matrix(As, Bs, Ks, T, delay, hold=hold[i])
        if spectral:  # a report; eigvals refuses nan or inf (the margin is -inf then)
            sr = max(sr, float(np.abs(np.linalg.eigvals(Psis)).max())
                     if np.isfinite(Psis).all() else np.nan)
        extra = Ml = Mh = None
        if p.size > 1:
            extra = 0.5 * cX * _derivative_bound(As, Bs, Ks, T, delay,
                                                 mo.norms[i] if mo.norms else None)
            n3 = As.shape[1]
            if Psis.shape[1] > n3:  # the rows of the inputs in flight, swapped
                lo_mix, hi_mix = Psis[:-1].copy(), Psis[1:].copy()
                lo_mix[:, n3:], hi_mix[:, n3:] = Psis[1:, n3:], Psis[:-1, n3:]
                Ml, Mh = Xh @ lo_mix @ Xhi, Xh @ hi_mix @ Xhi
            # else none (no delay, no hold states): the mixes are the grid's own matrices
        rho_max, j, cover_max = line_maxima(Xh @ Psis @ Xhi, Ml, Mh, extra,
                                            step=p.size if every_norm else COARSE_STEP)
        if rho_max > rho_grid or np.isnan(rho_max):
            rho_grid, worst = rho_max, float(p[j])
        if np.isfinite(rho_max) and cover_max < np.inf:
            rho_bound = max(rho_bound, cover_max, rho_max)
        else:  # a norm nan or inf (Python's max would drop a nan): not certified
            rho_bound = np.inf
    return SampledCertificate(float(T), float(delay), 1.0 - rho_bound, rho_grid, rho_bound,
                              sr, worst, nh, X)


def recheck_T(design, vessel, T: float, delay: float = 0.0, kin=None, kappas=(),
              n_grid: int = GRID_POINTS, prepared: Models | None = None,
              local: tuple | None = None) -> float:
    """Margin of the sampled-data certificate at ``T`` [s] and ``delay`` [s] (solver-free).

    The velocity-loop margin ``1 - rho_bound`` (positive: ``Psi(p)^T X Psi(p) < X`` on the
    whole ``p`` range, every ``q`` corner); with a kinematic law ``kin`` and the path's
    curvatures ``kappas`` also the local whole-loop margin ``1 - local_radius``, and the
    smaller of the two is returned. ``prepared``: the :func:`models` on ``n_grid`` points;
    ``local``: the :func:`local_models` of ``kappas``.
    """
    margin = check(design, vessel, T, delay, n_grid, prepared=prepared).margin
    if kin is not None and len(kappas):
        margin = min(margin, 1.0 - local_radius(design, vessel, kin, kappas, T, delay,
                                                prepared=local))
    return float(margin)


def t_max(design, vessel, delay: float = 0.0, delay_samples: float | None = None,
          kin=None, kappas=(), rtol: float = 1e-3, T_lo: float = 1e-3, T_hi: float = 1e3,
          n_grid: int = GRID_POINTS, prepared: Models | None = None,
          start: float | None = None, local: tuple | None = None) -> dict:
    """Largest certified sample period [s]: velocity loop, whole loop locally, and both.

    ``delay`` [s] fixed, or ``delay_samples`` (delay ``= delay_samples * T``) when given.
    For a fixed delay the ladder of :func:`first_failure` starts at ``max(T_lo, delay)``
    (one sample of delay): ``T_max`` is the end of a certified interval of periods above
    it. Shorter periods put more inputs in flight and enlarge the Lyapunov matrix, whose
    condition number scales the cover; they are judged by :func:`recheck_T` at the
    configured period (verify requires both). Returns ``dict(velocity=..., local=...,
    T_max=...)``; ``local`` is ``inf`` without ``kin``. The velocity-loop value uses the
    cover of :func:`check`, so it holds on the whole ``p`` range; the local one is exact
    for the linearization. The models (and the local linearizations, ``local``: their
    :func:`local_models` when already built) are built once and reused for every period.
    ``start`` [s]: where the velocity loop's search begins (a guess of ``T_max``, e.g. a
    related search's result; it changes the work, not the bracket, where the margin
    changes sign once on the ladder); without it, the ladder period below the loss of
    stability of the center matrix (:func:`center_radius`, a necessary condition of
    :func:`check`, cheap). The whole loop's search begins at the velocity loop's result.
    """
    if delay_samples is None and delay > 0:
        T_lo = max(T_lo, delay)

    def d_of(T):
        return delay_samples * T if delay_samples is not None else delay

    mo = prepared if prepared is not None else models(design, vessel, n_grid)
    if start is None:  # the ladder period below the center matrix's loss of stability
        start = first_failure(lambda T: 1.0 - center_radius(mo, T, d_of(T)), T_lo, T_hi,
                              rtol=1.0)
    vel = first_failure(lambda T: check(design, vessel, T, d_of(T), prepared=mo,
                                        spectral=False).margin, T_lo, T_hi, rtol, start)
    loc = np.inf
    if kin is not None and len(kappas):
        lin = local if local is not None else local_models(design, vessel, kin, kappas)
        loc = first_failure(lambda T: 1.0 - local_radius(design, vessel, kin, kappas, T,
                                                         d_of(T), prepared=lin),
                            T_lo, T_hi, rtol, vel if vel > 0 else start)
    return dict(velocity=float(vel), local=float(loc), T_max=float(min(vel, loc)))


# ------------------------------------------------------------------ the whole loop, locally
def _sampled_law(design, vessel, kin, x, kappa):
    """Held inputs ``(u, s_dot)`` the controller computes from ``x = (s1, y1, psi_f, nu)``.

    The feedforward law of :meth:`pfctl.control.Controller.command` written on the path
    errors (``dkappa/ds = 0`` inside a segment) [N, N, N m; m/s].
    """
    s1, y1, psi_f, nu = x[0], x[1], x[2], x[3:6]
    phi, phi_dot, s_dot, _ = kin.phi_and_rate(s1, y1, psi_f, kappa, 0.0, nu)
    z = nu - phi
    L = np.asarray(kin.coupling(s1, y1, psi_f), float)
    p_min, p_max = design.p_range
    p = np.clip(nu[0], p_min, p_max)
    K = interpolate_W(design.W_ends(), p, p_min, p_max) @ design.P
    mu = float(design.attrs["mu"])
    corr = np.linalg.solve(design.P, design.Kz_law @ z + L) / (2.0 * mu)
    u = K @ z + np.linalg.solve(vessel.B, phi_dot - vessel.A(p) @ phi - corr)
    return np.concatenate([u, [s_dot]])


def local_law(design, vessel, kin, x, kappa):
    """The law's ``(u, s_dot)`` at ``x = (s1, y1, psi_f, nu)`` on a segment of curvature
    ``kappa`` (the feedforward law written on the path errors, as the runtime computes it
    at a sample) [N, N, N m; m/s]; used by :mod:`pfctl.design.lag` as well."""
    return _sampled_law(design, vessel, kin, x, kappa)


def _flow(vessel, kappa, x, w):
    """``x_dot`` of ``(s1, y1, psi_f, nu)`` with held ``u = w[:3]`` and ``s_dot = w[3]``."""
    s1, y1, psi_f, nu = x[0], x[1], x[2], x[3:6]
    sd = w[3]
    c, s = np.cos(psi_f), np.sin(psi_f)
    return np.concatenate([
        [-sd * (1 - kappa * y1) + c * nu[0] - s * nu[1],
         -kappa * sd * s1 + s * nu[0] + c * nu[1],
         nu[2] - kappa * sd],
        vessel.Minv @ (vessel.B_u @ w[:3] - vessel.D(nu[0]) @ nu)])


def _jacobian(f, x0, scale):
    """Central differences with steps ``1e-6 scale`` per coordinate."""
    cols = []
    for i, sc in enumerate(scale):
        h = 1e-6 * sc
        e = np.zeros_like(x0)
        e[i] = h
        cols.append((f(x0 + e) - f(x0 - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def local_linearization(design, vessel, kin, kappa: float) -> tuple:
    """``(A_c, B_u, C_u, B_s, C_s)``: the flow linearized at the path point of curvature
    ``kappa`` in ``x`` (``A_c``) and in the held inputs ``u`` (``B_u``) and ``s_dot``
    (``B_s``), the held law in ``x`` (``C_u``, ``C_s``); central differences. Independent
    of ``T`` and the delay (see :func:`local_loop`)."""
    beta = np.arctan2(kin.v_d, kin.u_d)
    Vd = float(np.hypot(kin.u_d, kin.v_d))
    x0 = np.array([0.0, 0.0, -beta, kin.u_d, kin.v_d, kappa * Vd])
    w0 = _sampled_law(design, vessel, kin, x0, kappa)
    sx = np.array([1.0, 1.0, 1e-2, 1e-2, 1e-2, 1e-4])
    sw = np.concatenate([np.abs(np.linalg.inv(vessel.B_u)) @ vessel.tau_max * 1e-3, [1e-2]])
    Ac = _jacobian(lambda x: _flow(vessel, kappa, x, w0), x0, sx)
    Bc = _jacobian(lambda w: _flow(vessel, kappa, x0, w), w0, sw)
    Cw = _jacobian(lambda x: _sampled_law(design, vessel, kin, x, kappa), x0, sx)
    return Ac, Bc[:, :3], Cw[:3], Bc[:, 3:], Cw[3:]


def local_loop(design, vessel, kin, kappa: float, T: float, delay: float = 0.0,
               linearization: tuple | None = None):
    """The sampled whole loop linearized at the path: the one-period map (numpy).

    At ``s1 = y1 = 0``, ``psi_f = -beta``, ``nu = phi(0) = [u_d, v_d, kappa V_d]`` on a
    segment of curvature ``kappa`` the held law gives ``x_dot = 0``: an equilibrium of the
    sampled loop for every ``T`` and delay. The flow is linearized in ``x`` and in the
    held inputs ``w = (u, s_dot)``, the law in ``x`` (:func:`local_linearization`, or
    ``linearization`` when given); ``u`` is held with the delay, ``s_dot`` without (the
    runtime propagates ``s_{k+1} = s_k + T s_dot_k``). Spectral radius below one: the
    sampled nonlinear loop is locally exponentially stable there.
    """
    Ac, Bu, Cu, Bs, Cs = (linearization if linearization is not None
                          else local_linearization(design, vessel, kin, kappa))
    return loop_matrix(Ac, Bu, Cu, T, delay, B0=Bs, K0=Cs)


def local_models(design, vessel, kin, kappas) -> tuple:
    """:func:`local_linearization` at each distinct curvature of ``kappas``."""
    return tuple(local_linearization(design, vessel, kin, float(k))
                 for k in distinct(kappas))


def local_radius(design, vessel, kin, kappas, T: float, delay: float = 0.0,
                 prepared: tuple | None = None) -> float:
    """Largest spectral radius of :func:`local_loop` over the path's curvatures
    (``prepared``: their :func:`local_models`, reused across periods)."""
    lin = prepared if prepared is not None else local_models(design, vessel, kin, kappas)
    Psis = np.stack([local_loop(design, vessel, kin, 0.0, T, delay, linearization=li)
                     for li in lin])
    return float(np.abs(np.linalg.eigvals(Psis)).max())


REPORT_SAMPLE_TIME = 0.1
"""The period of the report's margins (10 Hz) [s]."""


def summary(design, vessel, kin, kappas, sample_time: float = 0.0,
            delay: float = 0.0) -> dict:
    """What ``design`` records and ``verify`` compares (numbers in SI) [s, -].

    ``T_max`` for the configured ``delay`` [s] (fixed in seconds), ``T_max_no_delay`` and
    ``T_max_one_sample`` (delay ``= T``), each with its ``_velocity`` and ``_local``
    parts; the margins of :func:`recheck_T` at 10 Hz without delay and with one sample
    of delay (``margin_10hz_no_delay``, ``margin_10hz_one_sample``); and for
    ``sample_time > 0`` the margin there (``sampling_margin``, pass iff > 0). ``kin``
    None: the velocity loop only (``_local`` entries ``inf``).
    """
    out = {}
    kw = dict(kin=kin, kappas=kappas)
    runs = [("no_delay", dict(delay=0.0)), ("one_sample", dict(delay_samples=1.0))]
    if delay > 0:
        runs.append(("configured", dict(delay=float(delay))))
    mo = models(design, vessel)  # shared by every t_max and recheck below
    lin = local_models(design, vessel, kin, kappas) if kin is not None and len(kappas) \
        else None
    start = None  # each search begins at the previous one's T_max
    for key, d in runs:
        r = t_max(design, vessel, **d, **kw, prepared=mo, start=start,  # type: ignore[arg-type]
                  local=lin)
        start = r["T_max"] if r["T_max"] > 0 else start
        out[f"T_max_{key}"] = r["T_max"]
        out[f"T_max_{key}_velocity"] = r["velocity"]
        out[f"T_max_{key}_local"] = r["local"]
    src = "configured" if delay > 0 else "no_delay"
    out["T_max"] = out[f"T_max_{src}"]
    out["T_max_velocity"] = out[f"T_max_{src}_velocity"]
    out["T_max_local"] = out[f"T_max_{src}_local"]
    for key in ("", "_velocity", "_local"):
        out.pop(f"T_max_configured{key}", None)
    out["T_max_delay"] = float(delay)
    T = REPORT_SAMPLE_TIME
    out["margin_10hz_no_delay"] = recheck_T(design, vessel, T, 0.0, kin, kappas, prepared=mo,
                                            local=lin)
    out["margin_10hz_one_sample"] = recheck_T(design, vessel, T, T, kin, kappas, prepared=mo,
                                              local=lin)
    same = {(T, 0.0): "margin_10hz_no_delay", (T, T): "margin_10hz_one_sample"}
    if sample_time > 0 and (float(sample_time), float(delay)) in same:  # computed above
        out["sampling_margin"] = out[same[float(sample_time), float(delay)]]
    elif sample_time > 0:
        out["sampling_margin"] = recheck_T(design, vessel, sample_time, delay, kin, kappas,
                                           prepared=mo, local=lin)
    return out
