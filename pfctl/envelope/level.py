"""Certified operating envelope: a level set ``{V1 <= c}`` that the certificate proves.

Feedforward law, nominal plant, no current, instantaneous thrust (docs/theory.md sec. 6.10).
Inside ``S_c = {V1 <= c}`` with ``V1 = s1^2/2 + y1^2/2 + e^2/(2 gamma) + mu z^T P z``
(``e = psi_f - delta(y1)``, ``z = nu - phi``) the level ``c`` is chosen so that

1. every thruster's commanded force ``f = T^+ tau_cmd`` stays below its limit (so the
   allocation is the linear one and ``tau = tau_cmd``): an analytic bound in ``z`` and a
   cell-wise bound with a Lipschitz margin in ``x = (s1, y1, e)``;
2. the surge speed ``u = u_d + z_u`` stays in the design range (scheduling not clipped);
3. ``|y1|, |s1| <= sqrt(2 c)`` stay inside C.1's region ``R_y``, ``R_s``;
4. ``|psi_f| < pi`` (no wrap of ``ssa`` inside the set).

Then ``V1_dot = W - z^T (Kz - mu (P F + F^T P)) z < 0`` on ``S_c`` minus the path, so
``S_c`` is forward invariant and every trajectory starting in it converges without
saturating. Glossary: ``e`` heading error relative to the approach angle [rad], ``z``
velocity error, ``xi = (s1, y1, e/sqrt(gamma))/sqrt(2c)`` (``V = c |xi|^2``),
``rho = sqrt((c - V)/mu)`` the radius of ``z^T P z <= rho^2`` left at ``x``. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .. import ad
from ..control import Controller
from ..design.polytope import distinct
from ..guidance import KinematicLaw
from .extra import extra_force
from .interval import certify
from .search import bisect as _bisect
from .search import coarse_level as _coarse_level
from .search import coarse_slope, coarse_slopes, predicted_level_rows
from .starts import start_box

SAT_RTOL = 1e-6
"""A sample is saturated at ``|f_i| >= f_max_i (1 - SAT_RTOL)`` (``simulate.record``)."""
LIPSCHITZ_SAFETY = 2.0
"""Factor on the largest difference quotient of the grid taken as Lipschitz constant."""
Y1_SIDE = 1e-9
"""One-sided offset [m] at ``y1 = 0``, where ``delta''`` (in ``phi_dot``) jumps."""
LAW_REASON = "the envelope is derived for the feedforward law with the corrected approach angle"


@dataclass(frozen=True)
class Envelope:
    """A certified level ``c`` with its user-facing box and the pieces to test a start."""

    level: float
    """``c`` [m^2]."""
    box: dict
    """Largest-volume axis-aligned box in ``S_c`` (all offsets together), half-widths:
    ``y1_max, s1_max`` [m], ``heading_error_max`` [rad], ``velocity_error_max`` [SI]."""
    per_axis: dict
    """Per-axis maxima with every other offset at 0 (same keys)."""
    limits: dict
    """The largest level each condition allows [m^2]; ``level`` is their minimum."""
    binding: str
    thrust_bound: np.ndarray
    """Proven bound of ``max |f_i| / f_max_i`` over ``S_c``, per thruster [-] (interval
    enclosures, :func:`rigorous_bound`; cells are bisected only until they clear
    ``1 - SAT_RTOL``, so a thruster near the limit reads close to it)."""
    lipschitz_share: np.ndarray
    """Share of each thruster's *estimated* bound (``thrust_bound_estimate``, the level
    search's vertex maximum plus Lipschitz margin) that is margin [-]."""
    curvatures: tuple  # path curvatures covered [1/m]
    law: KinematicLaw = field(repr=False)
    P: np.ndarray = field(repr=False)
    mu: float = 0.0
    thrust_bound_estimate: np.ndarray | None = None
    """The level search's bound (vertex maximum plus an estimated Lipschitz margin) [-]."""
    box_scale: float = 1.0
    box_s1_factor: float = 1.0
    """``box`` is the largest-volume box of ``S_c`` with ``s1_max`` times
    ``box_s1_factor`` and then all times ``box_scale``, so that a start built from it at
    any target is inside once re-errored at the closest point
    (:func:`pfctl.envelope.states.start_box`) [-]."""

    def V1(self, s1, y1, psi_f, z):
        """``V1`` [m^2] (the controller's)."""
        zPz = np.einsum("...i,ij,...j->...", np.asarray(z, float), self.P, np.asarray(z, float))
        return self.law.V(s1, y1, psi_f) + self.mu * zPz

    thrust_bound_method: str = "interval"
    """``interval`` (proven) or ``lipschitz_estimate`` (the current law, sec. 6.10.11)."""

    def to_dict(self) -> dict:
        """The ``envelope`` block of verify.json (without ``start_inside``)."""
        return dict(**self.box, level=self.level,
                        box=("largest-volume axis-aligned box of the set, s1_max times "
                         "box_s1_factor, all times box_scale: starts built from it at any "
                         "target are inside"),
                    box_scale=self.box_scale, box_s1_factor=self.box_s1_factor,
                    per_axis=self.per_axis, limits=self.limits, binding=self.binding,
                    thrust_bound=self.thrust_bound.tolist(),
                    thrust_bound_method=self.thrust_bound_method,
                    thrust_bound_estimate=(None if self.thrust_bound_estimate is None
                                           else self.thrust_bound_estimate.tolist()),
                    lipschitz_share=self.lipschitz_share.tolist(),
                    curvatures=list(self.curvatures))


@dataclass(frozen=True)
class _Model:
    """Everything the commanded force depends on, from the design and the built models."""

    ctrl: Controller
    T_pinv: np.ndarray
    f_max: np.ndarray
    A1: np.ndarray
    """``dA/dp`` [1/s per m/s] (``A`` is affine in ``p``; checked)."""
    R_y: float
    R_s: float
    tau_extra: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Bound per body axis of any further additive term of ``tau_cmd`` [N, N, N m] (e.g.
    a saturated force-bias estimate): THE one place to add it; :func:`extra_force` turns
    it into a per-thruster bound that every cell bound adds (both laws)."""
    # (pfctl/envelope/extra.py: extra_force)




def recheck_verdict(res: dict, c: float, V: str) -> dict:
    """The named checks of a solver-free recheck (``res`` from either law's recheck, with
    its Lyapunov function ``V`` = ``"V1"`` or ``"V_T"``: keys ``boundary_<V>dot_max``
    or ``boundary_<V>_dot_max``, ``<V>_relative_error``), ``res["checks"]`` and
    ``res["ok"]`` filled in."""
    rate = {"V1": "V1dot", "V_T": "V_T_dot"}[V]
    checks = dict(
        thrust=res["saturated"] == 0 and res["thrust_max"] <= res["thrust_bound"] * (1 + 1e-9),
        invariance=res[f"boundary_{rate}_max"] < 0,
        decrease=res[f"interior_{rate}_max"] <= 1e-9,
        speed_range=res["u_outside"] == 0, region=res["region_outside"] == 0,
        heading_wrap=res["wrapped"] == 0,
        states=res["errors_mismatch"] < 1e-6 * max(1.0, np.sqrt(2 * c))
        and res[f"{V}_relative_error"] < 1e-9)
    res["checks"] = checks
    res["ok"] = all(checks.values())
    return res

def applied(vessel, allocator, tau_cmd: np.ndarray, nu: np.ndarray):
    """``(saturated, nu_dot)`` of the design model driven by the force the allocation
    delivers for the rows of ``tau_cmd`` (the plain clip to ``tau_max`` without an
    allocator): the recheck's model of the plant, for both laws."""
    if allocator is not None:
        f = allocator.allocate_many(tau_cmd)
        sat = allocator.saturated(f, rtol=SAT_RTOL)
        tau = f @ allocator.thrusters.T.T
    else:
        sat = np.any(np.abs(tau_cmd) >= vessel.tau_max, axis=1)
        tau = np.clip(tau_cmd, -vessel.tau_max, vessel.tau_max)
    nu_dot = np.einsum("ij,nj->ni", vessel.Minv,
                       tau - np.einsum("nij,nj->ni", vessel.D(nu[:, 0]), nu))
    return sat, nu_dot

def _model(design, vessel, law, allocator=None) -> _Model:
    p_min, p_max = design.p_range
    ctrl = Controller(law="feedforward", kin=law, vessel=vessel, W_ends=design.W_ends(),
                      P=design.P, Kz=design.Kz_law, mu=float(design.attrs["mu"]),
                      p_min=p_min, p_max=p_max)
    if allocator is not None:
        T_pinv, f_max = allocator.T_pinv, allocator.thrusters.f_max
    else:  # per-DOF clipping at tau_max (simulate.record's saturation without thrusters)
        T_pinv, f_max = np.eye(3), np.asarray(vessel.tau_max, float)
    A_lo, A_hi = vessel.A(p_min), vessel.A(p_max)
    A1 = (A_hi - A_lo) / (p_max - p_min)
    mid = vessel.A(0.5 * (p_min + p_max))
    if not np.allclose(mid, 0.5 * (A_lo + A_hi), rtol=1e-9, atol=1e-12 * np.abs(A_lo).max()):
        raise ValueError("envelope: A(p) is not affine in p on the design range")
    return _Model(ctrl, np.asarray(T_pinv, float), np.asarray(f_max, float), A1,
                  float(design.attrs["R_y"]), float(design.attrs["R_s"]))


# ------------------------------------------------------------------ the force, split in z
def kinematic_terms(law: KinematicLaw, s1, y1, e, kappa):
    """``phi``, ``phi_dot`` at ``z = 0`` and its gradient in ``z``, and ``L``.

    ``r_d_dot`` is affine in ``nu`` (``x_dot = g1 s_dot + g2 nu``), so
    ``phi_dot = e3 (g0 + g . z)`` exactly; ``g`` is taken by three unit tangents. The four
    tangents (``nu = phi``, ``phi + e_j``) go through one dual pass: the derivative parts
    carry a leading axis of directions (every operation of :mod:`pfctl.ad` broadcasts the
    value against it, elementwise as four passes of ``phi_and_rate`` would).
    Returns ``(psi_f, phi (n,3), g0 (n,), g (n,3), L (n,3))``.
    """
    s1, y1, e = np.broadcast_arrays(*(np.asarray(a, float) for a in (s1, y1, e)))
    psi_f = e + law.delta(y1)
    zero = 0.0 * s1
    kap = kappa + zero
    r_d = law.yaw_rate(s1, y1, psi_f, kappa)[0]
    phi = np.stack([zero + law.u_d, zero + law.v_d, r_d], axis=-1)
    sd = law.target_speed(s1, psi_f)
    nus = np.stack([phi] + [phi + np.eye(3)[j] for j in range(3)])   # (4, n, 3)
    ds1, dy1, dpsi = law.kinematics(s1, y1, psi_f, kap, sd, nus)     # each (4, n)
    der = law.yaw_rate(ad.Dual(s1, ds1), ad.Dual(y1, dy1), ad.Dual(psi_f, dpsi),
                       ad.Dual(kap, zero * sd))[0].der
    der = np.broadcast_to(der, (4,) + s1.shape)
    g0 = der[0]
    g = np.stack([der[1 + j] - g0 for j in range(3)], axis=-1)
    return psi_f, phi, g0, g, law.coupling(s1, y1, psi_f)


def force_terms(m: _Model, s1, y1, e, kappa):
    """Thruster force at ``z = 0`` and the coefficients of its ``z`` part.

    ``tau_cmd = a(x) + B_u K(p) z + M e3 (g . z) + z_u (-M A1) phi - M P^-1 Kz z/(2 mu)``,
    ``a = M e3 g0 - M A(u_d) phi - M P^-1 L^T/(2 mu)``, ``p = u_d + z_u`` (in range).
    Returns ``f0 (n, nt)``, ``H (n, 2, nt, 3)`` (at both ends of the range: the true one is
    their convex combination) and ``c (n, nt)``: ``f = T^+ tau = f0 + H(p) z + z_u c``.
    """
    psi_f, phi, g0, g, L = kinematic_terms(m.ctrl.kin, s1, y1, e, kappa)
    return assemble(m, phi, g0, g, L)


def assemble(m: _Model, phi, g0, g, L):
    """``(f0, H, c)`` of :func:`force_terms` from the kinematic pieces of any law of the
    form ``u = K z + B^-1 (phi_dot - A(p) phi - P^-1 (Kz z + L^T)/(2 mu))`` with
    ``phi_dot = e3 (g0 + g . z)`` (the current law adds its estimate-rate part to ``f0``'s
    bound separately)."""
    c = m.ctrl
    ves, law, mu = c.vessel, c.kin, c.mu
    M = ves.B_u @ c.Binv                                  # tau = B_u K z + M ff
    Pinv = c.Pinv
    a = (np.outer(g0, M[:, 2]) - phi @ (M @ ves.A(law.u_d)).T - L @ (M @ Pinv).T / (2 * mu))
    f0 = a @ m.T_pinv.T
    Tm = m.T_pinv @ M                                       # (nt, 3)
    base = (m.T_pinv @ (-M @ Pinv @ c.Kz / (2 * mu)))[None]  # (1, nt, 3)
    Hg = Tm[None, :, 2, None] * g[:, None, :]               # (n, nt, 3)
    H = np.stack([base + Hg + (m.T_pinv @ ves.B_u @ (Wk @ c.P))[None]
                  for Wk in c.W_ends], axis=1)
    cz = phi @ (m.T_pinv @ (-M @ m.A1)).T
    return f0, H, cz


def thrust_bound_at(m: _Model, s1, y1, e, kappa):
    """``|f0|`` and ``beta`` with ``|f_i| <= |f0_i| + rho beta_i`` on ``z^T P z <= rho^2``.

    ``sup |h . z| = rho |P^-1/2 h|``; the ``z_u`` cross term with ``|z_u| <= rho
    sqrt(P^-1_11)``. Both (n, nt).
    """
    return z_bound(m, *force_terms(m, s1, y1, e, kappa))


def bound_terms(m: _Model, phi, g0, g, L):
    """``(|f0| + extra_force, beta)`` of :func:`thrust_bound_at` from the kinematic pieces,
    without forming ``H`` (n, 2, nt, 3): the row ``i`` of ``H_end`` is
    ``C_end,i + Tm_i g`` (``Tm = (T^+ M)_{:, 2}``, ``C_end`` constant), so
    ``|P^-1/2 h|^2 = C^T P^-1 C + 2 Tm_i (P^-1 C) . g + Tm_i^2 g^T P^-1 g`` (one
    (n, 3) x (3, 2 nt) product instead of the stack and its quadratic form; the same
    numbers to rounding, ``tests/test_envelope.py``)."""
    c = m.ctrl
    ves, law, mu, Pinv = c.vessel, c.kin, c.mu, c.Pinv
    M = ves.B_u @ c.Binv
    a = (np.outer(g0, M[:, 2]) - phi @ (M @ ves.A(law.u_d)).T - L @ (M @ Pinv).T / (2 * mu))
    f0 = a @ m.T_pinv.T
    Tm2 = (m.T_pinv @ M)[:, 2]                                      # (nt,)
    base = m.T_pinv @ (-M @ Pinv @ c.Kz / (2 * mu))                  # (nt, 3)
    C = np.stack([base + m.T_pinv @ ves.B_u @ (Wk @ c.P) for Wk in c.W_ends])  # (2, nt, 3)
    PC = C @ Pinv
    Q0 = np.sum(PC * C, axis=-1)                                     # (2, nt)
    gPg = np.sum((g @ Pinv) * g, axis=-1)                            # (n,)
    cross = (g @ PC.reshape(-1, 3).T).reshape(len(g), *Q0.shape)     # (n, 2, nt)
    q = Q0 + 2.0 * Tm2 * cross + (Tm2 ** 2) * gPg[:, None, None]
    lin = np.sqrt(np.maximum(q, 0.0)).max(axis=1)
    cz = phi @ (m.T_pinv @ (-M @ m.A1)).T
    return np.abs(f0) + extra_force(m), lin + np.abs(cz) * np.sqrt(Pinv[0, 0])


def z_bound(m: _Model, f0, H, cz):
    """``(|f0| + extra_force, beta)`` of :func:`thrust_bound_at` from the split."""
    Pinv = m.ctrl.Pinv
    lin = np.sqrt(np.einsum("nkti,ij,nktj->nkt", H, Pinv, H)).max(axis=1)
    return np.abs(f0) + extra_force(m), lin + np.abs(cz) * np.sqrt(Pinv[0, 0])


def rigorous_bound(m: _Model, c: float, curvatures, n: int) -> tuple[np.ndarray, bool]:
    """Proven ``sup_{S_c} |f_i| / f_max_i`` per thruster (max over the curvatures) and
    whether all are below ``1 - SAT_RTOL``: interval enclosures on the ``n``-grid's cells,
    bisected where they reach the limit (:func:`pfctl.envelope.interval.certify`)."""
    rs = [certify(m, c, k, n, 1 - SAT_RTOL) for k in curvatures]
    return (np.max([r["bound"] for r in rs], axis=0),
            all(r["certified"] for r in rs))


def _grid_bound(m: _Model, c: float, kappa: float, n: int):
    """Certified ``sup_{S_c} |f_i| / f_max_i`` on a cell grid in ``xi``, per thruster,
    and the share of each bound that is Lipschitz margin (at the cell that sets it).

    Cells are kept where they meet the unit ball (``min_cell |xi|^2 < 1``); there
    ``rho <= sqrt(c (1 - min_cell |xi|^2) / mu)`` exactly. ``y1 = 0`` is a face of the
    grid, its nodes evaluated one-sided (``Y1_SIDE``), so no cell straddles the jump of
    ``delta''``.
    """
    law, mu = m.ctrl.kin, m.ctrl.mu
    r = np.sqrt(2.0 * c)
    xs = np.linspace(-1.0, 1.0, n)
    half = np.linspace(0.0, 1.0, n // 2 + 1)
    out_b, out_share = np.zeros(len(m.f_max)), np.zeros(len(m.f_max))
    for side in (-1.0, 1.0):
        ys = side * half
        S, Y, E = np.meshgrid(xs, ys, xs, indexing="ij")
        y_phys = r * Y + side * Y1_SIDE
        lo = [np.where(v[:-1] * v[1:] <= 0, 0.0, np.minimum(v[:-1]**2, v[1:]**2))
              for v in (xs, ys)]  # smallest xi_k^2 on each cell's interval
        d2 = lo[0][:, None, None] + lo[1][None, :, None] + lo[0][None, None, :]
        # only the nodes a kept cell's bound reads (its own and its neighbours' in the
        # 3-block of the Lipschitz estimate: 71 % of the 41-grid); the others stay NaN,
        # which reaches no kept cell
        at = np.flatnonzero(needed_nodes(d2 < 1.0))
        A0, beta = (np.full((S.size, len(m.f_max)), np.nan) for _ in range(2))
        A0[at], beta[at] = node_bounds(m, r * S.ravel()[at], y_phys.ravel()[at],
                                       np.sqrt(law.gamma) * r * E.ravel()[at], kappa)
        shape = S.shape + (len(m.f_max),)
        A0, beta = A0.reshape(shape) / m.f_max, beta.reshape(shape) / m.f_max
        Acell, bcell = _cell_bound(A0), _cell_bound(beta)
        rho = np.sqrt(np.maximum(c * (1.0 - d2), 0.0) / mu)[..., None]
        total = (Acell[0] + rho * bcell[0])[d2 < 1.0]
        margin = (Acell[1] + rho * bcell[1])[d2 < 1.0]
        # a non-finite value that reaches a kept cell (an overflow, or a node the
        # selection above missed) bounds nothing: +inf, never dropped by argmax's NaN
        bad = ~(np.isfinite(total) & np.isfinite(margin))
        total, margin = np.where(bad, np.inf, total), np.where(bad, np.inf, margin)
        idx = (np.argmax(total, axis=0), np.arange(total.shape[1]))
        better = total[idx] > out_b
        with np.errstate(invalid="ignore"):  # inf / inf where the bound is +inf
            share = np.where(np.isinf(total[idx]), 1.0,
                             margin[idx] / np.maximum(total[idx], 1e-300))
        out_share = np.where(better, share, out_share)
        out_b = np.where(better, total[idx], out_b)
    return out_b, out_share


def needed_nodes(keep: np.ndarray) -> np.ndarray:
    """The nodes (n0, n1, n2) whose values :func:`_cell_bound` reads for the cells
    ``keep`` (n0-1, n1-1, n2-1): the corners of every cell in a kept cell's 3-block."""
    cells = keep.copy()
    for ax in range(cells.ndim):  # the 3-block, edge-clamped
        sl = [(slice(None),) * ax + (slice(a, b),) for a, b in ((1, None), (None, -1))]
        grown = cells.copy()
        grown[sl[0]] |= cells[sl[1]]
        grown[sl[1]] |= cells[sl[0]]
        cells = grown
    nodes = np.zeros(tuple(k + 1 for k in cells.shape), bool)
    for corner in np.ndindex(*(2,) * cells.ndim):
        nodes[tuple(slice(c, c + k) for c, k in zip(corner, cells.shape))] |= cells
    return nodes


NODE_CHUNK = 4096
"""Nodes per pass of :func:`node_bounds` (every operation is per node: chunks that stay
in cache, ~3x faster than one pass over the 41-grid's 17 661 nodes per side, the same
numbers)."""


def node_bounds(m: _Model, s1, y1, e, kappa):
    """:func:`bound_terms` of :func:`kinematic_terms` at the nodes ``(s1, y1, e)`` (1-d),
    in chunks of :data:`NODE_CHUNK`: ``(|f0| + extra, beta)`` (n, nt)."""
    law = m.ctrl.kin
    parts = [bound_terms(m, *kinematic_terms(law, s1[i:i + NODE_CHUNK], y1[i:i + NODE_CHUNK],
                                             e[i:i + NODE_CHUNK], kappa)[1:])
             for i in range(0, len(s1), NODE_CHUNK)]
    return np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts])


def _cell_bound(F):
    """Upper bound of a function over each grid cell from its node values ``F``
    (n0, ..., n_{d-1}, k) (any number ``d`` of grid axes): the largest vertex value plus a
    Lipschitz margin.

    Every point of a cell is within half a step, per axis, of its nearest vertex, so
    ``sup_cell F <= max_vertices F + sum_ax L_ax h_ax / 2``. ``L_ax h_ax`` is estimated
    as ``LIPSCHITZ_SAFETY`` times the largest difference along ``ax`` on the cell's
    edges and on those of its neighbouring cells (the 3^d block). Returns
    ``(bound, margin)``, each (n0-1, ..., k).
    """
    nd = F.ndim - 1

    def sl(ax, a, b):  # a basic slice along ax: a view, no copy
        return (slice(None),) * ax + (slice(a, b),)

    def cellmax(G, axes=None):
        for ax in range(nd) if axes is None else axes:
            G = np.maximum(G[sl(ax, None, -1)], G[sl(ax, 1, None)])
        return G

    def dilate(G):  # max over the 3-block, edge-clamped (max is exact: order-free)
        for ax in range(nd):
            H = G.copy()
            np.maximum(H[sl(ax, 1, None)], G[sl(ax, None, -1)], out=H[sl(ax, 1, None)])
            np.maximum(H[sl(ax, None, -1)], G[sl(ax, 1, None)], out=H[sl(ax, None, -1)])
            G = H
        return G

    margin = 0.0
    for ax in range(nd):
        dq = np.abs(np.diff(F, axis=ax))                  # along ax: already cell-sized
        dq = cellmax(dq, tuple(a for a in range(nd) if a != ax))
        margin = margin + LIPSCHITZ_SAFETY * dilate(dq) / 2
    return cellmax(F) + margin, margin


# ------------------------------------------------------------------ the level
def _coarse_slope(memo: dict, nn: int) -> float:
    """:func:`pfctl.envelope.search.coarse_slope` at the saturation limit."""
    return coarse_slope(memo, nn, 1 - SAT_RTOL)


def closed_form_limits(m: _Model) -> dict:
    """The levels [m^2] the speed range, C.1's region and the heading wrap allow."""
    c = m.ctrl
    law, mu, Pinv = c.kin, c.mu, c.Pinv
    du = min(law.u_d - c.p_min, c.p_max - law.u_d)
    lim = dict(speed_range=float(mu * du**2 / Pinv[0, 0]), region=0.5 * min(m.R_y, m.R_s)**2)
    dmax = lambda cc: (abs(law.beta) + float(np.arcsin(law.theta_a * np.sqrt(2 * cc)  # noqa: E731
                                                      / (np.sqrt(2 * cc) + law.eps))))
    lim["heading_wrap"] = _bisect(lambda cc: np.sqrt(2 * law.gamma * cc) + dmax(cc) < np.pi,
                                  lim["region"] * 100)
    return lim


def level_limits(m: _Model, curvatures, n: int = 41, memo: dict | None = None) -> dict:
    """The largest level each condition allows [m^2] (see the module docstring).

    ``memo``: filled with ``(c, n) -> [_grid_bound per curvature]`` of every evaluation.
    """
    memo = {} if memo is None else memo
    lim = closed_form_limits(m)
    hi = min(lim.values())

    def rows(cc, nn=n):  # per thruster, the largest over the curvatures
        key = (float(cc), nn)
        if key not in memo:
            memo[key] = [_grid_bound(m, cc, k, nn) for k in curvatures]
        return np.max([b for b, _ in memo[key]], axis=0)

    def bound(cc, nn=n):
        return float(rows(cc, nn).max())

    # any level a grid certifies is certified: bracket on a coarse grid, refine on n by
    # log-log Newton steps with the coarse grid's slope (as the current law, 6.10.11)
    coarse = max(n // 2, 11)
    lo = _coarse_level(lambda cc: bound(cc, coarse), hi, 1 - SAT_RTOL)
    if lo >= hi:  # thrust is not what binds below hi: say how far it would go
        lim["thrust"] = _bisect(lambda cc: bound(cc) < 1 - SAT_RTOL, hi * 64, lo=hi)
    elif lo > 0:
        lim["thrust"] = predicted_level_rows(rows, min(hi, 2 * lo),
                                             coarse_slopes(memo, coarse, 1 - SAT_RTOL), hi,
                                             1 - SAT_RTOL)
    else:
        lim["thrust"] = 0.0
    return lim


def _box(c, law, P, mu):
    """Largest-volume axis-aligned box in ``S_c``: half of ``c`` each to ``x`` and ``z``.

    ``x``: ``a_k = sqrt(c_x / (3 w_k))`` for ``V = sum w_k x_k^2``; ``z``: maximize
    ``prod h`` with ``mu max_corners (s h)^T P (s h) <= c_z`` (pattern search in log h).
    """
    cx = cz = 0.5 * c
    signs = np.array([[1, a, b] for a in (1, -1) for b in (1, -1)], float)

    def corner(h):
        return float(max((s * h) @ P @ (s * h) for s in signs))

    def score(t):
        h = np.exp(np.r_[0.0, t])
        return np.sum(np.log(h)) - 1.5 * np.log(corner(h))

    t = np.log(np.sqrt(np.diag(P)[0] / np.diag(P)[1:]))
    cur, step = score(t), 1.0
    dirs = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    while step > 1e-7:
        for d in step * dirs:
            v = score(t + d)
            if v > cur:
                t, cur = t + d, v
                break
        else:
            step *= 0.5
    h = np.exp(np.r_[0.0, t]) * np.sqrt(cz / (mu * corner(np.exp(np.r_[0.0, t])))) * (1 - 1e-9)
    ax = np.sqrt(2 * cx / 3) * (1 - 1e-9)
    return dict(y1_max=float(ax), s1_max=float(ax),
                heading_error_max=float(np.sqrt(2 * law.gamma * cx / 3) * (1 - 1e-9)),
                velocity_error_max=[float(v) for v in h])


QUICK_DEPTH = 4
"""Bisections of :func:`quick_proof` on its start grid of half the steps (one more than
:func:`rigorous_bound`'s three: the same finest cells)."""


def quick_proof(m: _Model, c: float, curvatures, n: int) -> tuple[np.ndarray, bool]:
    """:func:`rigorous_bound` for the level a sweep's design task attaches: first from a
    start grid with half the steps and one more bisection (the cells of both nest, and the
    finest are the same), which proves paper_circle's level in 35 000 cell enclosures
    instead of 58 000; if that does not prove it, :func:`rigorous_bound` decides. A proof
    on any grid is a proof. Interval enclosures are inclusion-monotone, so every cell of
    the standard grid lies in a proven cell of the quick one or is split into the same
    children (``tests/test_envelope.py``: verify's proof at the attached level holds when
    this one does).
    The bound returned is the quick grid's (looser for thrusters far from the limit);
    verify reports its own."""
    nq = (n - 1) // 2 + 1
    if (n - 1) % 4 or nq < 11:  # the grids do not nest: the standard proof only
        return rigorous_bound(m, c, curvatures, n)
    rs = [certify(m, c, k, nq, 1 - SAT_RTOL, max_depth=QUICK_DEPTH) for k in curvatures]
    if all(r["certified"] for r in rs):
        return np.max([r["bound"] for r in rs], axis=0), True
    return rigorous_bound(m, c, curvatures, n)


def proven_limits(m: _Model, curvatures, n: int = 41, memo: dict | None = None,
                  quick: bool = False):
    """:func:`level_limits`, then the level proven (:func:`rigorous_bound`, or first
    :func:`quick_proof` with ``quick``): if the estimate's level is refuted, the largest
    proven one (bisection on :func:`rigorous_bound`). Returns ``(limits, (thrust_bound,
    proven))`` at the binding level."""
    lim = level_limits(m, curvatures, n, memo)
    c = float(min(lim.values()))
    proof = quick_proof if quick else rigorous_bound
    rig = proof(m, c, curvatures, n) if c > 0 else (np.zeros(len(m.f_max)), True)
    if not rig[1]:  # the estimate's level is refuted: the proven one
        lim["thrust"] = _bisect(lambda cc: rigorous_bound(m, cc, curvatures, n)[1],
                                lim["thrust"], rtol=5e-3)
        c = float(min(lim.values()))
        rig = rigorous_bound(m, c, curvatures, n) if c > 0 else (np.zeros(len(m.f_max)), True)
    return lim, rig


def curvatures(path) -> tuple:
    """The path's distinct curvatures, sorted [1/m] (:func:`pfctl.design.polytope.distinct`)."""
    return tuple(float(v) for v in distinct(path.k))


def design_limits(design, vessel, path, law: KinematicLaw, allocator=None,
                  n: int = 41) -> dict:
    """The level limits a sweep's design task attaches to a design (:func:`proven_limits`
    with :func:`quick_proof`), without the user-facing box and start check of
    :func:`compute` (verify rebuilds the envelope from them: the same level, since a quick
    proof implies the standard one and a failed one falls back to it)."""
    m = _model(design, vessel, law, allocator)
    curv = curvatures(path)
    return {k: float(v) for k, v in proven_limits(m, curv, n, quick=True)[0].items()}


def compute(design, vessel, path, law: KinematicLaw, allocator=None, n: int = 41,
            limits: dict | None = None) -> Envelope:
    """The envelope of a design on a built vessel, path, kinematic law and allocator
    (None: thrust limited per DOF at ``vessel.tau_max``).

    ``limits``: a stored result of :func:`level_limits` (design.h5): no search then; the
    closed-form limits are recomputed and the thrust bound is evaluated at the level only,
    so ``thrust_bound`` says whether the stored level is certified (all below
    ``1 - SAT_RTOL``).
    """
    m = _model(design, vessel, law, allocator)
    curv = curvatures(path)
    memo: dict = {}
    if limits is None:
        lim, rig = proven_limits(m, curv, n, memo)
    else:
        lim = dict({k: float(v) for k, v in limits.items()}, **closed_form_limits(m))
        c = float(min(lim.values()))
        rig = rigorous_bound(m, c, curv, n) if c > 0 else (np.zeros(len(m.f_max)), True)
    binding = min(lim, key=lim.get)
    c = float(lim[binding])
    bounds = memo.get((c, n)) or [_grid_bound(m, c, k, n) for k in curv]
    k = np.argmax([b for b, _ in bounds], axis=0)
    tb_est = np.array([bounds[kk][0][i] for i, kk in enumerate(k)])
    share = np.array([bounds[kk][1][i] for i, kk in enumerate(k)])
    tb = rig[0]
    mu, P = m.ctrl.mu, design.P
    sh = 1 - 1e-9  # strictly inside
    per_axis = dict(y1_max=float(np.sqrt(2 * c)) * sh, s1_max=float(np.sqrt(2 * c)) * sh,
                    heading_error_max=float(np.sqrt(2 * law.gamma * c)) * sh,
                    velocity_error_max=[float(np.sqrt(c / mu * m.ctrl.Pinv[j, j])) * sh
                                        for j in range(3)])
    env = Envelope(level=c, box=_box(c, law, P, mu), per_axis=per_axis,
                   limits={k: float(v) for k, v in lim.items()}, binding=binding,
                   thrust_bound=tb, lipschitz_share=share,
                   curvatures=curv, law=law, P=np.asarray(P, float), mu=mu,
                   thrust_bound_estimate=tb_est)
    if not c > 0:
        return env
    box, f, k = start_box(env, path, env.box)
    return replace(env, box=box, box_scale=k, box_s1_factor=f)
