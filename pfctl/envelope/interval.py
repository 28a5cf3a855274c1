"""Rigorous cell bound of the commanded thruster force by interval arithmetic
(docs/theory.md sec. 6.10.2a), for the feedforward law without current.

:class:`Iv` is a vectorized interval (``lo``, ``hi`` arrays) with outward rounding; it
works inside :class:`pfctl.ad.Dual` numbers, so ``r_d_dot`` and ``grad r_d`` are enclosed
by the same dual passes the law uses. :func:`cell_bound` encloses ``|f0_i|`` and
``beta_i`` of :func:`pfctl.envelope.level.thrust_bound_at` on boxes of ``(s1, y1, e)``;
:func:`certify` runs it on the grid of :func:`pfctl.envelope.level._grid_bound` and bisects
every cell whose enclosure does not clear the limit (branch and bound). No I/O.
"""

from __future__ import annotations

import numpy as np

from .. import ad
from .extra import extra_force

_U = 4.0 * np.finfo(float).eps


def _down(x):
    """``x - |x| U - 1e-300`` (in place on a temporary: the same operations, in order)."""
    x = np.asarray(x, float)
    if x.ndim == 0:
        return x - np.abs(x) * _U - 1e-300
    t = np.abs(x)
    t *= _U
    np.subtract(x, t, out=t)
    t -= 1e-300
    return t


def _up(x):
    """``x + |x| U + 1e-300`` (in place on a temporary: the same operations, in order)."""
    x = np.asarray(x, float)
    if x.ndim == 0:
        return x + np.abs(x) * _U + 1e-300
    t = np.abs(x)
    t *= _U
    np.add(x, t, out=t)
    t += 1e-300
    return t


class Iv:
    """Interval ``[lo, hi]`` (arrays), outward rounded after every operation."""

    __slots__ = ("lo", "hi")
    __array_priority__ = 200

    def __init__(self, lo, hi=None):
        self.lo = np.asarray(lo, float)
        self.hi = self.lo if hi is None else np.asarray(hi, float)

    @staticmethod
    def of(x):
        return x if isinstance(x, Iv) else Iv(x)

    def __add__(self, o):
        if isinstance(o, ad.Dual):
            return NotImplemented
        o = Iv.of(o)
        return Iv(_down(self.lo + o.lo), _up(self.hi + o.hi))

    __radd__ = __add__

    def __neg__(self):
        return Iv(-self.hi, -self.lo)

    def __sub__(self, o):
        if isinstance(o, ad.Dual):
            return NotImplemented
        return self + (-Iv.of(o))

    def __rsub__(self, o):
        return Iv.of(o) + (-self)

    def __mul__(self, o):
        if isinstance(o, ad.Dual):
            return NotImplemented
        if not isinstance(o, Iv):  # a point: two products (min and max are exact)
            a, b = self.lo * o, self.hi * o
            return Iv(_down(np.minimum(a, b)), _up(np.maximum(a, b)))
        p1, p2, p3, p4 = self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi
        return Iv(_down(np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))),
                  _up(np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))))

    __rmul__ = __mul__

    def recip(self):
        if np.any((self.lo <= 0) & (self.hi >= 0)):
            raise ValueError("interval division by an interval containing 0")
        return Iv(_down(1.0 / self.hi), _up(1.0 / self.lo))

    def __truediv__(self, o):
        if isinstance(o, ad.Dual):
            return NotImplemented
        return self * Iv.of(o).recip()

    def __rtruediv__(self, o):
        return Iv.of(o) * self.recip()

    def __pow__(self, n):
        if n == 2:
            a, b = self.lo**2, self.hi**2
            lo = np.where((self.lo <= 0) & (self.hi >= 0), 0.0, np.minimum(a, b))
            return Iv(_down(lo), _up(np.maximum(a, b)))
        if n == 3:
            return Iv(_down(self.lo**3), _up(self.hi**3))
        raise ValueError("Iv power: 2 or 3 only")

    def sup_abs(self):
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def __array_ufunc__(self, ufunc, method, *args, **kw):
        if method != "__call__":
            return NotImplemented
        binary = {np.add: "__add__", np.subtract: "__sub__", np.multiply: "__mul__",
                  np.true_divide: "__truediv__"}
        if ufunc in binary:
            return getattr(Iv.of(args[0]), binary[ufunc])(args[1])
        x = Iv.of(args[0])
        if ufunc is np.negative:
            return -x
        if ufunc is np.cos:
            return _cos(x)
        if ufunc is np.sin:
            return _cos(x - np.pi / 2)
        if ufunc in (np.arcsin, np.sqrt):  # increasing
            return Iv(_down(ufunc(x.lo)), _up(ufunc(x.hi)))
        return NotImplemented


def _cos(x: Iv) -> Iv:
    """Exact range of ``cos`` on ``[lo, hi]`` (then rounded outwards)."""
    a, b = x.lo, x.hi
    ca, cb = np.cos(a), np.cos(b)
    lo = np.minimum(ca, cb)
    hi = np.maximum(ca, cb)
    k = np.ceil(a / (2 * np.pi))
    hi = np.where(2 * np.pi * k <= b, 1.0, hi)             # a maximum inside
    k = np.ceil((a - np.pi) / (2 * np.pi))
    lo = np.where(2 * np.pi * k + np.pi <= b, -1.0, lo)    # a minimum inside
    wide = b - a >= 2 * np.pi
    return Iv(np.where(wide, -1.0, np.maximum(_down(lo), -1.0)),
              np.where(wide, 1.0, np.minimum(_up(hi), 1.0)))


def _sinc(x):
    """``sin(x)/x`` on intervals inside ``|x| < 2`` (even, decreasing in ``|x|``; its
    derivative is odd and decreasing there), for :class:`Iv` and Dual of :class:`Iv`."""
    if isinstance(x, ad.Dual):
        v = x.val
        return ad.Dual(_sinc(v), _dsinc(v) * x.der)
    if np.any(x.sup_abs() >= 2.0):
        raise ValueError("interval sinc: |x| >= 2")
    amin = np.where((x.lo <= 0) & (x.hi >= 0), 0.0, np.minimum(np.abs(x.lo), np.abs(x.hi)))
    return Iv(_down(np.sinc(x.sup_abs() / np.pi)), _up(np.sinc(amin / np.pi)))


def _dsinc_pt(t):
    t = np.asarray(t, float)
    safe = np.where(np.abs(t) < 1e-4, 1.0, t)
    return np.where(np.abs(t) < 1e-4, -t / 3.0 + t**3 / 30.0,
                    (safe * np.cos(safe) - np.sin(safe)) / safe**2)


def _dsinc(x: Iv) -> Iv:
    return Iv(_down(_dsinc_pt(x.hi)), _up(_dsinc_pt(x.lo)))


# ------------------------------------------------------------------ the law on intervals
def _delta(law, y1, side):
    """``(delta, delta_y)`` on one side of ``y1 = 0`` (``|y1| = side y1``: no kink)."""
    d = side * y1 + law.eps
    a = law.theta_a * y1 / d
    de = -law.beta + law.sign * ad.arcsin(a)
    dy = law.sign * law.theta_a * law.eps / (d * d * ad.sqrt(1.0 - a * a))
    return de, dy


def _yaw_rate(law, s1, y1, psi_f, kappa, side):
    """:meth:`pfctl.guidance.KinematicLaw.yaw_rate` on one side of ``y1 = 0`` (the same
    formula; the interval sinc). Returns ``(r_d, s_dot, delta, delta_y)``."""
    sd = law.K1 * s1 + law.u_d * ad.cos(psi_f) - law.v_d * ad.sin(psi_f)
    de, dy = _delta(law, y1, side)
    e = psi_f - de
    ydot_d = -kappa * sd * s1 + law.u_d * ad.sin(psi_f) + law.v_d * ad.cos(psi_f)
    sigma = ad.cos(0.5 * (psi_f + de) + law.beta) * _sinc(0.5 * e)
    r_d = kappa * sd + dy * ydot_d - law.K2 * e - law.gamma * y1 * law.V_d * sigma
    return r_d, sd, de, dy


def _lin(coef, xs, const=0.0):
    """``const + sum_j coef_j x_j`` for intervals ``x_j`` and float ``coef_j``."""
    out = Iv.of(const + 0.0 * xs[0].lo)
    for a, x in zip(coef, xs):
        if a != 0.0:
            out = out + float(a) * x
    return out


def _stack(ivs) -> Iv:
    """Intervals of one shape stacked on a new leading axis."""
    return Iv(np.stack([np.broadcast_to(v.lo, ivs[0].lo.shape) for v in ivs]),
              np.stack([np.broadcast_to(v.hi, ivs[0].lo.shape) for v in ivs]))


def cell_bound(m, s1: Iv, y1: Iv, e: Iv, kappa: float, side: float):
    """Enclosures ``(sup |f0_i|, sup beta_i)`` (n, nt) [N] over the boxes ``s1 x y1 x e``
    (all on the ``side`` of ``y1 = 0``): :func:`pfctl.envelope.level.thrust_bound_at`'s
    terms, with ``tau_extra`` added to ``|f0|``."""
    law = m.ctrl.kin
    D = ad.Dual
    psi_f = e + _delta(law, y1, side)[0]
    r_d, sd, _, dy = _yaw_rate(law, s1, y1, psi_f, kappa, side)
    cf, sf = ad.cos(psi_f), ad.sin(psi_f)
    # r_d_dot at nu = phi: the law's tangent (measured kinematics with nu = phi)
    ds1 = -sd * (1 - kappa * y1) + law.u_d * cf - law.v_d * sf
    dy1 = -kappa * sd * s1 + law.u_d * sf + law.v_d * cf
    dpsi = r_d - kappa * sd
    # the four tangents (the motion, then the unit ones of s1, y1, psi_f) in one dual pass:
    # the derivative parts carry a leading axis of directions, every operation is
    # elementwise, so each direction's enclosure is that of its own pass
    zero, one = Iv(0.0 * s1.lo), Iv(1.0 + 0.0 * s1.lo)
    der = _yaw_rate(law, D(s1, _stack([ds1, one, zero, zero])),
                    D(y1, _stack([dy1, zero, one, zero])),
                    D(psi_f, _stack([dpsi, zero, zero, one])), kappa, side)[0].der
    g0, r_s, r_y, r_p = (Iv(der.lo[j], der.hi[j]) for j in range(4))
    g = (r_s * cf + r_y * sf, -1.0 * (r_s * sf) + r_y * cf, r_p)
    e_ = psi_f - _delta(law, y1, side)[0]   # = e, kept as the law computes it
    gy = y1 - e_ * dy / law.gamma
    L = (s1 * cf + gy * sf, -1.0 * (s1 * sf) + gy * cf, e_ / law.gamma)
    return assemble(m, r_d, g0, g, L)


def assemble(m, r_d, g0, g, L, extra=0.0):
    """``(sup |f0_i| + tau_extra part + extra_i, sup beta_i)`` (n, nt) [N] from enclosures
    of ``r_d``, ``g0``, ``g`` (3) and ``L`` (3): :func:`pfctl.envelope.level.assemble`
    and :func:`pfctl.envelope.level.z_bound` on intervals (``extra``: a further (n, nt)
    bound added to ``|f0|``, e.g. the current law's ``Vu_dot`` part)."""
    c = m.ctrl
    law, ves, mu = c.kin, c.vessel, c.mu
    M = ves.B_u @ c.Binv
    T = m.T_pinv
    nt = T.shape[0]
    Am = T @ M @ ves.A(law.u_d)
    Lm = T @ M @ c.Pinv / (2 * mu)
    Tm = T @ M
    f0_abs, beta = [], []
    w, U = np.linalg.eigh(c.P)
    Pmh = U @ np.diag(w**-0.5) @ U.T
    base = T @ (-M @ c.Pinv @ c.Kz / (2 * mu))
    Wends = [T @ ves.B_u @ (Wk @ c.P) for Wk in c.W_ends]
    A1m = T @ (-M @ m.A1)
    for i in range(nt):
        f0 = (_lin([Tm[i, 2]], [g0], -(Am[i, 0] * law.u_d + Am[i, 1] * law.v_d))
              + _lin([-Am[i, 2]], [r_d]) + _lin(-Lm[i], L))
        f0_abs.append(f0.sup_abs())
        lin = 0.0
        for W in Wends:
            h = [_lin([Tm[i, 2]], [g[j]], base[i, j] + W[i, j]) for j in range(3)]
            v = [_lin(Pmh[k], h) for k in range(3)]  # P^-1/2 h (P^-1/2 symmetric)
            lin = np.maximum(lin, np.sqrt(sum(vk.sup_abs() ** 2 for vk in v)))
        cz = _lin([A1m[i, 2]], [r_d], A1m[i, 0] * law.u_d + A1m[i, 1] * law.v_d)
        beta.append(_up(lin + cz.sup_abs() * np.sqrt(c.Pinv[0, 0])))
    return (_up(np.stack(f0_abs, -1) + extra_force(m)[None] + extra), np.stack(beta, -1))


# ------------------------------------------------------------------ the grid, bisected
def _boxes(n: int, side: float):
    """Cells of :func:`pfctl.envelope.level._grid_bound`'s grid on one side that meet
    the unit ball, as ``(lo, hi)`` (k, 3) in ``xi``."""
    xs = np.linspace(-1.0, 1.0, n)
    ys = side * np.linspace(0.0, 1.0, n // 2 + 1)
    ya, yb = np.minimum(ys[:-1], ys[1:]), np.maximum(ys[:-1], ys[1:])
    ii, jj, kk = np.meshgrid(np.arange(n - 1), np.arange(len(ya)), np.arange(n - 1),
                          indexing="ij")
    lo = np.stack([xs[ii], ya[jj], xs[kk]], -1).reshape(-1, 3)
    hi = np.stack([xs[ii + 1], yb[jj], xs[kk + 1]], -1).reshape(-1, 3)
    keep = _d2(lo, hi) < 1.0
    return lo[keep], hi[keep]


def _d2(lo, hi):
    """Smallest ``|xi|^2`` on each box (closest point of a box to the origin)."""
    return np.sum(np.where(lo * hi <= 0, 0.0, np.minimum(lo**2, hi**2)), axis=-1)


def _totals(m, c, kappa, side, lo, hi):
    """Enclosure of ``max_i (|f0_i| + rho beta_i) / f_max_i`` on each box (k, nt)."""
    law = m.ctrl.kin
    r = np.sqrt(2.0 * c)
    sc = np.array([r, r, np.sqrt(law.gamma) * r])
    a, b = lo * sc, hi * sc
    A0, beta = cell_bound(m, Iv(a[:, 0], b[:, 0]), Iv(a[:, 1], b[:, 1]),
                          Iv(a[:, 2], b[:, 2]), kappa, side)
    rho = np.sqrt(np.maximum(c * (1.0 - _d2(lo, hi)), 0.0) / m.ctrl.mu)[:, None]
    return (A0 + rho * beta) / m.f_max


def certify(m, c: float, kappa: float, n: int = 41, limit: float = 1.0,
            max_depth: int = 3, chunk: int = 20000) -> dict:
    """Rigorous ``sup_{S_c} |f_i| / f_max_i`` per thruster (up to outward-rounded
    floating point): interval enclosures on the grid's cells; every cell whose enclosure
    reaches ``limit`` is bisected in all three axes, up to ``max_depth`` times.
    Returns ``bound`` (nt,), ``certified`` (all below ``limit``), ``cells`` evaluated,
    ``left`` (cells at ``limit`` after the last bisection)."""
    return branch_and_bound(
        ((side, *_boxes(n, side)) for side in (-1.0, 1.0)),
        lambda side, lo, hi: _totals(m, c, kappa, side, lo, hi),
        lambda lo, hi: _d2(lo, hi) < 1.0, len(m.f_max), limit, max_depth, chunk)


def branch_and_bound(boxes, totals, keep, nt: int, limit: float, max_depth: int,
                     chunk: int) -> dict:
    """The bisection loop of :func:`certify` (shared with the current law's five axes).

    ``boxes``: ``(side, lo, hi)`` per branch of the heading lift; ``totals(side, lo, hi)``:
    the ``(k, nt)`` enclosures of ``|f_i| / f_max_i`` on the boxes; ``keep(lo, hi)``: the
    children that still meet the set. Every box whose enclosure reaches ``limit`` is split
    into its ``2^d`` halves, up to ``max_depth`` times."""
    bound = np.zeros(nt)
    cells, left = 0, 0
    for side, lo, hi in boxes:
        for depth in range(max_depth + 1):
            tot = np.concatenate([totals(side, lo[i:i + chunk], hi[i:i + chunk])
                                  for i in range(0, len(lo), chunk)]) if len(lo) else \
                np.zeros((0, nt))
            cells += len(lo)
            bad = np.any(tot >= limit, axis=1)
            if depth == max_depth or not bad.any():
                bound = np.maximum(bound, tot.max(axis=0, initial=0.0))
                left += int(bad.sum())
                break
            bound = np.maximum(bound, tot[~bad].max(axis=0, initial=0.0))
            lo, hi = split_boxes(lo[bad], hi[bad])
            inside = keep(lo, hi)
            lo, hi = lo[inside], hi[inside]
    return dict(bound=bound, certified=bool(left == 0 and np.all(bound < limit)),
                cells=cells, left=left)


def split_boxes(lo, hi):
    """Each box split into its ``2^d`` halves (``d`` = number of axes)."""
    mid = 0.5 * (lo + hi)
    out_lo, out_hi = [], []
    for bits in np.ndindex(*(2,) * lo.shape[1]):
        bsel = np.array(bits, bool)
        out_lo.append(np.where(bsel, mid, lo))
        out_hi.append(np.where(bsel, hi, mid))
    return np.concatenate(out_lo), np.concatenate(out_hi)
