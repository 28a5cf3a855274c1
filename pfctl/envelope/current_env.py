"""The envelope of the current-compensating law ``feedforward_current`` (docs/theory.md
sec. 6.10.11): a sublevel set ``{V_T <= c}`` of its strict Lyapunov function
``V_T = V1 + beta W_o`` (sec. 9.5, ``beta`` the law's own), certified for every constant
current ``|V_c| <= current_max`` and every estimate the saturation allows.

The commanded force depends on the current only through the estimate: ``c^ = R(psi_c)^T Vu``
(``|Vu| < r1 = 1.2 current_max``; it sets the crab angle, the target speed and ``r_d``)
and ``Vu_dot`` (in ``phi_dot``; ``|Vu_dot| <= k2 |q~|``). So the cell bound of
:mod:`.level` runs on five axes ``(s1, y1, e, c^_s, c^_y)`` (``psi_c = 0`` without loss:
nothing else depends on the path heading), ``phi_dot``'s ``Vu_dot`` part is bounded by
``|G| k2 q~_max`` with ``q~_max`` from ``beta W_o <= c``. Glossary as in :mod:`.level`;
``xi = (q~, V~)`` the observer error, ``P_o`` its Lyapunov matrix. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .. import ad
from .. import current as current_mod
from .level import (
    SAT_RTOL,
    Y1_SIDE,
    Envelope,
    _box,
    _cell_bound,
    _coarse_slope,
    _model,
    assemble,
    bound_terms,
)
from .search import bisect as _bisect
from .search import predicted_level as _predicted_level
from .starts import start_box

N_C = 9
"""Nodes per axis of the estimate grid ``(c^_s, c^_y)`` on ``[-r1, r1]^2``."""


@dataclass(frozen=True)
class CurrentEnvelope(Envelope):
    """:class:`Envelope` of the current law: ``level`` is the level of ``V_T``; ``box``
    and ``per_axis`` are those of ``{V1 <= c}`` (an estimate that has converged,
    ``W_o = 0``), valid for every current up to ``current_max``."""

    claw: Any = field(default=None, repr=False)
    beta: float = float("nan")
    """Weight of ``W_o`` in ``V_T`` [m^2 s^2] (the law's, ``current.from_spec``)."""
    Po: np.ndarray = field(default_factory=lambda: np.eye(2), repr=False)
    current_max: float = 0.0
    q_tilde_max: float = 0.0
    """``sup |q~|`` on the set [m], ``sqrt(c (P_o^-1)_11 / beta)``."""
    estimate_max: float = 0.0
    """``sup |Vu|`` on the set [m/s] (:func:`estimate_radius`), the disk the bound covers."""
    beta_b: float = 0.0
    """Weight of the bias observer's ``W_b`` in ``V_T`` (sec. 9.11; 0: no bias observer)."""
    Pb: np.ndarray = field(default_factory=lambda: np.eye(2), repr=False)
    bias_force_max: tuple = (0.0, 0.0, 0.0)
    """``sup |S(M b_hat)|`` per body axis on the set [N, N, N m] (:func:`bias_force_bound`),
    the extra force of :mod:`.extra` the bound adds."""

    @property
    def observer_error_max(self) -> float:
        """Largest ``|V~(0)|`` (with ``q~(0) = 0``) of a start on the path with ``z = 0``
        inside: ``sqrt(c / (beta P_o,22))`` [m/s]."""
        return float(np.sqrt(self.level / (self.beta * self.Po[1, 1])))

    def V1_at(self, s1, y1, psi_f, z, psi_c, Vu):
        """``V1`` with the crab angle of the estimate ``Vu`` (..., 2) [m^2]."""
        zPz = np.einsum("...i,ij,...j->...", np.asarray(z, float), self.P, np.asarray(z, float))
        Vu = np.asarray(Vu, float)
        return self.claw.V(s1, y1, psi_f, psi_c, Vu[..., 0], Vu[..., 1]) + self.mu * zPz

    def W_o(self, q_t, V_t):
        """``sum_i xi_i^T P_o xi_i`` of the observer errors ``q~, V~`` (..., 2)."""
        P = self.Po
        q_t, V_t = np.asarray(q_t, float), np.asarray(V_t, float)
        return np.sum(P[0, 0] * q_t**2 + 2 * P[0, 1] * q_t * V_t + P[1, 1] * V_t**2, -1)

    def W_b(self, e, g):
        """``sum_i (e_i, g_i) P_b (e_i, g_i)^T`` of the bias observer's errors (..., 3)."""
        P = self.Pb
        e, g = np.asarray(e, float), np.asarray(g, float)
        return np.sum(P[0, 0] * e**2 + 2 * P[0, 1] * e * g + P[1, 1] * g**2, -1)

    def estimate_age(self, share: float = 0.5) -> float:
        """Time [s] after which an estimate started at zero (``V~(0) = V_c``,
        ``q~(0) = 0``) leaves ``1 - share`` of the level to ``V1`` for every current up to
        ``current_max``: ``beta W_o(t) <= share c`` (``W_o`` decreases, ``W_o' = -|xi|^2``)."""
        from scipy.linalg import expm

        A = self.claw.observer.A
        f = lambda t: self.beta * self.current_max**2 * float(  # noqa: E731
            expm(A * t)[:, 1] @ self.Po @ expm(A * t)[:, 1]) - share * self.level
        if f(0.0) <= 0:
            return 0.0
        hi = 1.0
        while f(hi) > 0:
            hi *= 2
        lo = 0.0
        while hi - lo > 1e-3 * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
        return float(hi)

    def to_dict(self) -> dict:
        out = super().to_dict()
        out.update(
            lyapunov="V_T = V1 + beta W_o (docs/theory.md sec. 9.5); level is V_T's",
            beta=self.beta, current_max=self.current_max, q_tilde_max=self.q_tilde_max,
            estimate_max=self.estimate_max, beta_b=self.beta_b,
            bias_force_max=list(self.bias_force_max),
            observer_assumption=("box and per_axis: the estimate has converged at the start "
                                 "(W_o = 0), any constant current up to current_max; "
                                 "a start with observer error xi is inside iff "
                                 "V1 + beta W_o(xi) <= level"),
            observer_error_max=self.observer_error_max,
            estimate_age_half_level=self.estimate_age(0.5))
        return out


# ------------------------------------------------------------------ the force
def kinematic_terms(claw, s1, y1, e, kappa, cs, cy):
    """``phi``, ``g0``, ``g`` (as :func:`pfctl.envelope.level.kinematic_terms`), ``G``
    (n, 2): the gradient of ``r_d_dot`` in ``Vu_dot`` (path frame), and ``L``, at the
    estimate ``c^ = (cs, cy)`` (``psi_c = 0``). ``r_d_dot`` is affine in ``nu`` and
    ``Vu_dot``, so unit tangents give the gradients exactly. Returns
    ``(psi_f, phi, g0, g, G, L)``."""
    kin = claw.kin
    s1, y1, e, cs, cy = np.broadcast_arrays(*(np.asarray(a, float) for a in (s1, y1, e, cs, cy)))
    zero = 0.0 * s1
    psi_f = e + claw.approach(y1, cy / kin.V_d)[0]
    base = claw.parts(s1, y1, psi_f, kappa + zero, zero, cs, cy)
    sd = base["s_dot"]
    phi = np.stack([zero + kin.u_d, zero + kin.v_d, base["r_d"]], axis=-1)
    cf, sf = np.cos(psi_f), np.sin(psi_f)

    # r_d_dot along the six directions (nu = phi, phi + e_j; Vu_dot = e_k) in one dual
    # pass: the derivative parts carry a leading axis of directions (every operation of
    # :mod:`pfctl.ad` broadcasts the value against it, elementwise as six passes would).
    nus = [phi] + [phi + np.eye(3)[j] for j in range(3)] + [phi, phi]
    cdots = [(0.0, 0.0)] * 4 + [(1.0, 0.0), (0.0, 1.0)]
    ds1 = np.stack([-sd * (1 - kappa * y1) + nu[..., 0] * cf - nu[..., 1] * sf + cs
                    for nu in nus])
    dy1 = np.stack([-kappa * sd * s1 + nu[..., 0] * sf + nu[..., 1] * cf + cy for nu in nus])
    dpsi = np.stack([nu[..., 2] - kappa * sd for nu in nus])
    dcs, dcy = (np.stack([zero + cd[k] for cd in cdots]) for k in range(2))
    der = claw.parts(ad.Dual(s1, ds1), ad.Dual(y1, dy1), ad.Dual(psi_f, dpsi),
                     ad.Dual(kappa + zero, zero), ad.Dual(zero, zero + kappa * sd),
                     ad.Dual(cs, dcs), ad.Dual(cy, dcy))["r_d"].der
    der = np.broadcast_to(der, (6,) + s1.shape)
    g0 = der[0]
    g = np.stack([der[1 + j] - g0 for j in range(3)], axis=-1)
    G = np.stack([der[4 + j] - g0 for j in range(2)], axis=-1)
    L = claw.coupling(s1, base["g_y"], e, psi_f, kin.gamma)
    return psi_f, phi, g0, g, G, L


def force_terms(m, claw, s1, y1, e, kappa, cs, cy):
    """``(f0, H, cz, Gf)``: :func:`pfctl.envelope.level.force_terms` for the current law
    plus ``Gf`` (n, nt, 2), the thruster force per unit ``Vu_dot`` (path frame):
    ``f = f0 + H(p) z + z_u cz + Gf . R(psi_c)^T Vu_dot``."""
    _, phi, g0, g, G, L = kinematic_terms(claw, s1, y1, e, kappa, cs, cy)
    f0, H, cz = assemble(m, phi, g0, g, L)
    Tm = m.T_pinv @ m.ctrl.vessel.B_u @ m.ctrl.Binv
    return f0, H, cz, Tm[None, :, 2, None] * G[:, None, :]


def thrust_bound_at(m, claw, s1, y1, e, kappa, cs, cy, vdot_max: float):
    """``(A0, beta)`` with ``|f_i| <= A0_i + rho beta_i`` on ``z^T P z <= rho^2`` and
    ``|Vu_dot| <= vdot_max`` [m/s^2]: ``A0 = |f0| + extra + |Gf_i| vdot_max``."""
    _, phi, g0, g, G, L = kinematic_terms(claw, s1, y1, e, kappa, cs, cy)
    A0, beta = bound_terms(m, phi, g0, g, L)  # z_bound of force_terms' split, without H
    Tm = m.T_pinv @ m.ctrl.vessel.B_u @ m.ctrl.Binv
    return A0 + np.abs(Tm[:, 2])[None, :] * np.linalg.norm(G, axis=-1)[:, None] * vdot_max, beta


def _grid_bound(m, claw, c: float, kappa: float, n: int, vdot_max: float, n_c: int = N_C,
                r_est: float | None = None):
    """Certified ``sup |f_i| / f_max_i`` over ``{V1 <= c}`` and every estimate
    ``|c^| <= r_est`` (default ``r1``), per thruster, and the Lipschitz share (5-axis
    cells: ``xi`` as in :func:`pfctl.envelope.level._grid_bound`, ``c^`` on
    ``[-r_est, r_est]^2``, cells meeting the disk kept)."""
    law, mu = m.ctrl.kin, m.ctrl.mu
    r1 = claw.sat.r1 if r_est is None else float(r_est)
    r = np.sqrt(2.0 * c)
    xs = np.linspace(-1.0, 1.0, n)
    half = np.linspace(0.0, 1.0, n // 2 + 1)
    cg = np.linspace(-r1, r1, n_c)
    nt = len(m.f_max)
    out_b, out_share = np.zeros(nt), np.zeros(nt)
    lo_c = np.where(cg[:-1] * cg[1:] <= 0, 0.0, np.minimum(cg[:-1]**2, cg[1:]**2))
    disk = (lo_c[:, None] + lo_c[None, :]) < r1**2
    for side in (-1.0, 1.0):
        ys = side * half
        S, Y, E = np.meshgrid(xs, ys, xs, indexing="ij")
        sh = S.shape
        A0 = np.zeros(sh + (n_c, n_c, nt))
        bt = np.zeros_like(A0)
        row = sh + (n_c,)  # one vectorized pass per estimate row (cache-sized arrays)
        pts = [np.broadcast_to(v, row).ravel() for v in (
            (r * S)[..., None], (r * Y + side * Y1_SIDE)[..., None],
            (np.sqrt(law.gamma) * r * E)[..., None], cg)]
        for i, cs in enumerate(cg):
            a, b = thrust_bound_at(m, claw, pts[0], pts[1], pts[2], kappa, cs, pts[3],
                                   vdot_max)
            A0[:, :, :, i] = (a / m.f_max).reshape(row + (nt,))
            bt[:, :, :, i] = (b / m.f_max).reshape(row + (nt,))
        Acell, bcell = _cell_bound(A0), _cell_bound(bt)
        lo = [np.where(v[:-1] * v[1:] <= 0, 0.0, np.minimum(v[:-1]**2, v[1:]**2))
              for v in (xs, ys)]
        d2 = lo[0][:, None, None] + lo[1][None, :, None] + lo[0][None, None, :]
        rho = np.sqrt(np.maximum(c * (1.0 - d2), 0.0) / mu)[..., None, None, None]
        keep = (d2 < 1.0)[..., None, None] & disk[None, None, None]
        total = (Acell[0] + rho * bcell[0])[keep]
        margin = (Acell[1] + rho * bcell[1])[keep]
        idx = (np.argmax(total, axis=0), np.arange(nt))
        better = total[idx] > out_b
        out_share = np.where(better, margin[idx] / np.maximum(total[idx], 1e-300), out_share)
        out_b = np.where(better, total[idx], out_b)
    return out_b, out_share


# ------------------------------------------------------------------ the level
def law_of(spec, design, ctrl, path):
    """The current law of a spec (``current.from_spec``: its ``beta`` is the one the run
    records ``V_T`` with)."""
    return current_mod.from_spec(spec.design, ctrl, path)


def closed_form_limits(m, claw) -> dict:
    """Speed range and region as without current; the heading wrap with the crab angle:
    ``|delta| <= |beta| + asin(tanh(atanh(r1/V_d) + atanh(theta_a r/(r + eps))))``."""
    from .level import closed_form_limits as base

    lim = base(m)
    law = m.ctrl.kin
    rho = claw.sat.r1 / law.V_d

    def ok(cc):
        r = np.sqrt(2 * cc)
        a = np.tanh(np.arctanh(rho) + np.arctanh(law.theta_a * r / (r + law.eps)))
        return np.sqrt(2 * law.gamma * cc) + abs(law.beta) + float(np.arcsin(a)) < np.pi

    lim["heading_wrap"] = _bisect(ok, lim["region"] * 100)
    return lim


def q_tilde_max(c: float, beta: float, Po) -> float:
    """``sup |q~|`` on ``beta W_o <= c`` [m]: ``sqrt(c (P_o^-1)_11 / beta)`` (both axes
    together: ``sum_i q~_i^2 <= (P_o^-1)_11 sum_i xi_i^T P_o xi_i``)."""
    return float(np.sqrt(c * np.linalg.inv(Po)[0, 0] / beta))


def estimate_radius(claw, c: float, beta: float, Po) -> float:
    """``sup |Vu|`` on ``{V_T <= c}`` for currents up to ``r0`` [m/s]:
    ``min(r1, r0 + V~_max)``, ``V~_max = sqrt(c (P_o^-1)_22 / beta)`` (``S`` is 1-Lipschitz
    and the identity on ``|V| <= r0``, so ``|S(V_c - V~) - V_c| <= |V~|``)."""
    v = float(np.sqrt(c * np.linalg.inv(Po)[1, 1] / beta))
    return float(min(claw.sat.r1, claw.sat.r0 + v))


def bias_force_bound(claw, ctrl, c: float) -> np.ndarray:
    """``sup |S(M b_hat)_i|`` on ``{V_T <= c}`` per body axis [N, N, N m] (0 without an
    enabled bias observer): on the nominal model the bias is 0, so ``M b_hat = -M g`` with
    ``|g| <= sqrt(c (P_b^-1)_22 / beta_b)``; ``|S_i| <= min(|f_hat_i|, f1_i)``."""
    bo = claw.bias
    if bo is None or not bo.enabled or not claw.beta_b > 0:
        return np.zeros(3)
    g = np.sqrt(c * np.linalg.inv(bo.P)[1, 1] / claw.beta_b)
    return np.minimum(np.linalg.norm(ctrl.vessel.M, axis=1) * g, bo.f1)


def compute(design, spec, vessel, path, law, allocator=None, n: int = 21,
            limits: dict | None = None, tau_extra=None,
            memo: dict | None = None) -> CurrentEnvelope:
    """The envelope of the current law (see the module docstring); ``limits``: stored
    result (no search); ``tau_extra``: a further bounded force per body axis [N, N, N m];
    ``memo``: grid bounds by ``(level, grid)`` already evaluated for these same arguments
    (filled in; ``envelope_of`` keeps one per design and spec)."""
    m = _model(design, vessel, law, allocator)
    extra0 = np.zeros(3) if tau_extra is None else np.asarray(tau_extra, float)
    claw = law_of(spec, design, m.ctrl, path)

    def m_at(cc):  # the bias observer's subtracted force enters as an extra force
        return replace(m, tau_extra=extra0 + bias_force_bound(claw, m.ctrl, cc))

    Po, beta, k2 = claw.observer.P, float(claw.beta), claw.observer.k2
    curv = tuple(float(k) for k in np.unique(np.asarray(path.k, float)))
    memo = {} if memo is None else memo

    def bounds(cc, nn=n):
        if (cc, nn) not in memo:
            vd = k2 * q_tilde_max(cc, beta, Po)
            memo[(cc, nn)] = [_grid_bound(m_at(cc), claw, cc, k, nn, vd,
                                          N_C if nn == n else 5,
                                          estimate_radius(claw, cc, beta, Po))
                              for k in curv]
        return memo[(cc, nn)]

    def bound(cc, nn=n):
        return max(b.max() for b, _ in bounds(float(cc), nn))

    lim = closed_form_limits(m, claw)
    if limits is None:  # any level a grid certifies is certified: coarse bracket, refine
        hi = min(lim.values())
        coarse = max(7, (n - 1) // 2 + 1)
        lo = _bisect(lambda cc: bound(cc, coarse) < 1 - SAT_RTOL, hi, rtol=2e-2)
        lim["thrust"] = (_predicted_level(bound, min(hi, 2 * lo), _coarse_slope(memo, coarse),
                                          hi, 1 - SAT_RTOL) if 0 < lo < hi else lo)
    else:
        lim = dict({k: float(v) for k, v in limits.items()}, **lim)
    binding = min(lim, key=lim.get)
    c = float(lim[binding])
    mu, P = m.ctrl.mu, design.P
    sh = 1 - 1e-9
    per_axis = dict(y1_max=float(np.sqrt(2 * c)) * sh, s1_max=float(np.sqrt(2 * c)) * sh,
                    heading_error_max=float(np.sqrt(2 * law.gamma * c)) * sh,
                    velocity_error_max=[float(np.sqrt(c / mu * m.ctrl.Pinv[j, j])) * sh
                                        for j in range(3)])
    nt = len(m.f_max)
    tb, share = np.zeros(nt), np.zeros(nt)
    if c > 0:
        bb = bounds(c)  # on the fine grid: says whether a stored level is certified
        k = np.argmax([b for b, _ in bb], axis=0)
        tb = np.array([bb[kk][0][i] for i, kk in enumerate(k)])
        share = np.array([bb[kk][1][i] for i, kk in enumerate(k)])
    env = CurrentEnvelope(
        level=c, box=_box(c, law, P, mu) if c > 0 else dict.fromkeys(per_axis, 0.0),
        per_axis=per_axis, limits={k: float(v) for k, v in lim.items()}, binding=binding,
        thrust_bound=tb, lipschitz_share=share, curvatures=curv, law=law,
        thrust_bound_estimate=tb, thrust_bound_method="lipschitz_estimate",
        P=np.asarray(P, float), mu=mu, claw=claw, beta=beta, Po=Po,
        current_max=float(claw.sat.r0), q_tilde_max=q_tilde_max(c, beta, Po),
        estimate_max=estimate_radius(claw, c, beta, Po), beta_b=float(claw.beta_b),
        Pb=claw.bias.P if claw.bias is not None else np.eye(2),
        bias_force_max=tuple(float(v) for v in bias_force_bound(claw, m.ctrl, c)))
    if not c > 0:
        return env
    box, f, k = start_box(env, path, env.box, ratio=_start_ratio(env, path))
    return replace(env, box=box, box_scale=k, box_s1_factor=f)


# ------------------------------------------------------------------ states
def currents(r0: float, k: int = 8) -> np.ndarray:
    """Estimates the start box is checked at: 0 and ``k`` directions at ``r0/2``, ``r0``."""
    a = 2 * np.pi * np.arange(k) / k
    d = np.stack([np.cos(a), np.sin(a)], -1)
    return np.concatenate([np.zeros((1, 2)), 0.5 * r0 * d, r0 * d])


def state_from_errors(claw, path, s, s1, y1, e, z, Vu):
    """``(eta, nu)`` with errors ``(s1, y1, e)`` (``e`` relative to the crab angle of the
    estimate ``Vu`` (..., 2) NED) and velocity error ``z`` at target ``s``."""
    from ..guidance import ssa

    s1, y1, e = (np.asarray(a, float) for a in (s1, y1, e))
    Vu = np.broadcast_to(np.asarray(Vu, float), s1.shape + (2,))
    p, psi_c, kappa = path.point(s), path.heading(s), path.curvature(s)
    cs, cy = claw.frame(psi_c, Vu[..., 0], Vu[..., 1])
    psi_f = e + claw.approach(y1, cy / claw.kin.V_d)[0]
    c, sn = np.cos(psi_c), np.sin(psi_c)
    eta = np.stack([p[..., 0] + c * s1 - sn * y1, p[..., 1] + sn * s1 + c * y1,
                    ssa(psi_c + psi_f)], axis=-1)
    r_d = claw.parts(s1, y1, psi_f, kappa, psi_c, Vu[..., 0], Vu[..., 1])["r_d"]
    kin = claw.kin
    phi = np.stack([0 * s1 + kin.u_d, 0 * s1 + kin.v_d, r_d], axis=-1)
    return eta, phi + np.asarray(z, float)


def errors_at_closest(claw, path, eta, nu, Vu, hint=None, window: float = 0.0):
    """``(s1, y1, psi_f, z, psi_c)`` with the target at the closest path point and the
    estimate ``Vu`` (rows)."""
    from ..guidance import path_errors
    from .starts import _closest_near

    eta, nu = np.atleast_2d(np.asarray(eta, float)), np.atleast_2d(np.asarray(nu, float))
    Vu = np.broadcast_to(np.asarray(Vu, float), (len(eta), 2))
    s = (np.atleast_1d(path.closest(eta[:, :2])) if hint is None else
         _closest_near(path, eta[:, :2], np.asarray(hint, float), window))
    s1, y1, psi_f, psi_c, kappa = path_errors(eta, s, path)
    r_d = claw.parts(s1, y1, psi_f, kappa, psi_c, Vu[:, 0], Vu[:, 1])["r_d"]
    kin = claw.kin
    phi = np.stack([0 * s1 + kin.u_d, 0 * s1 + kin.v_d, r_d], axis=-1)
    return s1, y1, psi_f, nu - phi, psi_c


def _start_ratio(env: CurrentEnvelope, path):
    """``ratio(s, X, window) -> max V1 / c`` over the estimates of :func:`currents` (the
    converged estimate ``Vu = V_c``) for :func:`pfctl.envelope.starts.start_box`."""
    cur = currents(env.current_max)

    def ratio(s, X, window):
        worst = 0.0
        for Vu in cur:
            eta, nu = state_from_errors(env.claw, path, s, X[:, 0], X[:, 1], X[:, 2],
                                        X[:, 3:], Vu)
            s1, y1, psi_f, z, psi_c = errors_at_closest(env.claw, path, eta, nu, Vu,
                                                        hint=s, window=window)
            worst = max(worst, float(np.max(env.V1_at(s1, y1, psi_f, z, psi_c, Vu))))
        return worst / env.level

    return ratio


def start_V_T(env: CurrentEnvelope, path, eta, nu, V_c, q_hat=None, V_hat=None,
              nu_hat=None, b_hat=None) -> float:
    """``V_T`` of a start [m^2]: errors at the closest point with the law's estimate
    ``Vu = S(V_hat)``; by default as the simulation starts (``q_hat = q``, ``V_hat = 0``,
    ``nu_hat = nu``, ``b_hat = 0``; the nominal model's bias is 0)."""
    eta, nu = np.asarray(eta, float), np.asarray(nu, float)
    q_hat = eta[:2] if q_hat is None else np.asarray(q_hat, float)
    V_hat = np.zeros(2) if V_hat is None else np.asarray(V_hat, float)
    Vu = np.array([float(v) for v in env.claw.sat.apply(V_hat[0], V_hat[1])])
    s1, y1, psi_f, z, psi_c = errors_at_closest(env.claw, path, eta, nu, Vu)
    V1 = env.V1_at(s1, y1, psi_f, z, psi_c, Vu)
    e_b = np.zeros(3) if nu_hat is None else nu - np.asarray(nu_hat, float)
    g_b = np.zeros(3) if b_hat is None else -np.asarray(b_hat, float)
    return float(V1[0] + env.beta * env.W_o(eta[:2] - q_hat, np.asarray(V_c, float) - V_hat)
                 + env.beta_b * env.W_b(e_b, g_b))
