"""Rigorous cell bound for the current law (docs/theory.md sec. 6.10.11): the crab-angle
law of :class:`pfctl.current.CurrentLaw` on intervals of ``(s1, y1, e, c^_s, c^_y)``
(``psi_c = 0`` without loss), with the same dual passes as :func:`pfctl.current.command`,
and the branch and bound of :mod:`.interval` on five axes. No I/O."""

from __future__ import annotations

import numpy as np

from .. import ad
from .interval import Iv, _d2, _sinc, _up, assemble, branch_and_bound


def _approach(kin, y1, rho, side):
    """:meth:`pfctl.current.CurrentLaw.approach` on one side of ``y1 = 0``."""
    d = side * y1 + kin.eps
    sg = kin.theta_a * y1 / d
    den = 1.0 + rho * sg
    a = (rho + sg) / den
    root = ad.sqrt(1.0 - a * a)
    return (-kin.beta - ad.arcsin(a),
            -1.0 * ((1.0 - rho * rho) / (den * den) * kin.theta_a * kin.eps / (d * d * root)),
            -1.0 * ((1.0 - sg * sg) / (den * den * root)))


def _parts(kin, s1, y1, psi_f, kappa, c_s, c_y, side):
    """:meth:`pfctl.current.CurrentLaw.parts` at ``psi_c = 0`` (``(c_s, c_y)`` given,
    their tangents carrying the path frame's turn): ``(r_d, s_dot, g_y, e)``."""
    rho = c_y / kin.V_d
    sd = kin.K1 * s1 + kin.u_d * ad.cos(psi_f) - kin.v_d * ad.sin(psi_f) + c_s
    de, d_y, d_rho = _approach(kin, y1, rho, side)
    e = psi_f - de
    ydot_d = -kappa * sd * s1 + kin.u_d * ad.sin(psi_f) + kin.v_d * ad.cos(psi_f) + c_y
    delta_dot = d_y * ydot_d - d_rho * kappa * sd * c_s / kin.V_d
    sigma = ad.cos(0.5 * (psi_f + de) + kin.beta) * _sinc(0.5 * e)
    r_d = kappa * sd + delta_dot - kin.K2 * e - kin.gamma * y1 * kin.V_d * sigma
    return r_d, sd, y1 - e * d_y / kin.gamma, e


def cell_bound(m, claw, s1, y1, e, c_s, c_y, kappa: float, side: float, vdot_max: float):
    """Enclosures ``(sup A0_i, sup beta_i)`` (n, nt) [N] of
    :func:`pfctl.envelope.current_env.thrust_bound_at` over boxes (all :class:`Iv`)."""
    kin = claw.kin
    D = ad.Dual
    psi_f = e + _approach(kin, y1, c_y / kin.V_d, side)[0]
    r_d, sd, _, _ = _parts(kin, s1, y1, psi_f, kappa, c_s, c_y, side)
    cf, sf = ad.cos(psi_f), ad.sin(psi_f)
    zero, one = Iv(0.0 * s1.lo), Iv(1.0 + 0.0 * s1.lo)

    def rate(t_s1, t_y1, t_psi, t_cs, t_cy):
        return _parts(kin, D(s1, t_s1), D(y1, t_y1), D(psi_f, t_psi), kappa, D(c_s, t_cs),
                      D(c_y, t_cy), side)[0].der

    # r_d_dot at nu = phi, Vu_dot = 0: the path frame turns at kappa s_dot
    turn = kappa * sd
    g0 = rate(-sd * (1 - kappa * y1) + kin.u_d * cf - kin.v_d * sf + c_s,
              -kappa * sd * s1 + kin.u_d * sf + kin.v_d * cf + c_y, r_d - turn,
              turn * c_y, -1.0 * (turn * c_s))
    r_s = rate(one, zero, zero, zero, zero)
    r_y = rate(zero, one, zero, zero, zero)
    r_p = rate(zero, zero, one, zero, zero)
    G = (rate(zero, zero, zero, one, zero), rate(zero, zero, zero, zero, one))
    g = (r_s * cf + r_y * sf, -1.0 * (r_s * sf) + r_y * cf, r_p)
    _, _, gy, e_ = _parts(kin, s1, y1, psi_f, kappa, c_s, c_y, side)
    L = (s1 * cf + gy * sf, -1.0 * (s1 * sf) + gy * cf, e_ / kin.gamma)
    Tm = m.T_pinv @ m.ctrl.vessel.B_u @ m.ctrl.Binv
    Gn = np.sqrt(G[0].sup_abs() ** 2 + G[1].sup_abs() ** 2)
    extra = np.abs(Tm[:, 2])[None] * Gn[:, None] * vdot_max
    return assemble(m, r_d, g0, g, L, extra=_up(extra))


def _boxes(n: int, n_c: int, r_est: float, side: float):
    """Five-axis cells (``xi`` and ``c^``) of the current grid meeting the ball and the
    disk ``|c^| <= r_est``: ``(lo, hi)`` (k, 5), ``xi`` unitless, ``c^`` [m/s]."""
    xs = np.linspace(-1.0, 1.0, n)
    ys = side * np.linspace(0.0, 1.0, n // 2 + 1)
    ya, yb = np.minimum(ys[:-1], ys[1:]), np.maximum(ys[:-1], ys[1:])
    cg = np.linspace(-r_est, r_est, n_c)
    idx = np.stack(np.meshgrid(np.arange(n - 1), np.arange(len(ya)), np.arange(n - 1),
                               np.arange(n_c - 1), np.arange(n_c - 1), indexing="ij"),
                   -1).reshape(-1, 5)
    lo = np.stack([xs[idx[:, 0]], ya[idx[:, 1]], xs[idx[:, 2]], cg[idx[:, 3]],
                   cg[idx[:, 4]]], -1)
    hi = np.stack([xs[idx[:, 0] + 1], yb[idx[:, 1]], xs[idx[:, 2] + 1], cg[idx[:, 3] + 1],
                   cg[idx[:, 4] + 1]], -1)
    keep = (_d2(lo[:, :3], hi[:, :3]) < 1.0) & (_d2(lo[:, 3:], hi[:, 3:]) < r_est**2)
    return lo[keep], hi[keep]


def _totals(m, claw, c, kappa, side, lo, hi, vdot_max):
    law = m.ctrl.kin
    r = np.sqrt(2.0 * c)
    sc = np.array([r, r, np.sqrt(law.gamma) * r, 1.0, 1.0])
    a, b = lo * sc, hi * sc
    A0, beta = cell_bound(m, claw, *(Iv(a[:, j], b[:, j]) for j in range(5)), kappa, side,
                          vdot_max)
    rho = np.sqrt(np.maximum(c * (1.0 - _d2(lo[:, :3], hi[:, :3])), 0.0) / m.ctrl.mu)[:, None]
    return (A0 + rho * beta) / m.f_max


def certify(m, claw, c: float, kappa: float, n: int, n_c: int, r_est: float,
            vdot_max: float, limit: float = 1.0, max_depth: int = 2,
            chunk: int = 20000) -> dict:
    """:func:`pfctl.envelope.interval.certify` on the five axes (bisection of the three
    ``xi`` axes and the two of ``c^``: 32 children)."""
    return branch_and_bound(
        ((side, *_boxes(n, n_c, r_est, side)) for side in (-1.0, 1.0)),
        lambda side, lo, hi: _totals(m, claw, c, kappa, side, lo, hi, vdot_max),
        lambda lo, hi: ((_d2(lo[:, :3], hi[:, :3]) < 1.0)
                        & (_d2(lo[:, 3:], hi[:, 3:]) < r_est**2)),
        len(m.f_max), limit, max_depth, chunk)
