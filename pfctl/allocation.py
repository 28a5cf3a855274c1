"""Thrust allocation: ``tau = T f`` with ``|f_i| <= f_max_i`` (Fossen 2011, sec. 12.3).

Fast path: the minimum-norm solution ``f = T^+ tau`` (one 6x3 product), exact whenever it
lies inside the limits. Otherwise the box-constrained least-squares problem
``min |Wt (T f - tau)|^2 + lambda |f/f_max|^2`` over ``|f| <= f_max`` is solved exactly, with
``Wt = diag(1/tau_max)`` so that surge, sway and yaw errors are weighed as fractions of
capacity; the tiny ``lambda`` term picks the smallest-effort solution among equals and makes
the problem strictly convex (one minimizer).

Exact solver, batched (:meth:`Allocator.solve_box`): in the scaled thrusts ``x = f/f_max``
the problem is ``min |A x - b|^2``, ``|x| <= 1``, ``b = [Wt tau; 0]``. Its minimizer is
the one point that meets the KKT conditions for some active set: each thruster free,
at ``+1`` or at ``-1`` (``3^n`` patterns). For a fixed pattern the candidate is linear in
``tau`` (``x = G_p w + c_p``, ``w = Wt tau``: the free part is the least-squares solution
with the fixed part moved to the right-hand side), and so is its gradient
``g = A^T (A x - b)``. Every ``G_p, c_p`` and gradient map is computed once per allocator;
a batch of rows then costs a few elementwise passes over (k, 2n, 3^n) arrays. For each
row the pattern with the smallest KKT violation (free ``|x_i| - 1 > 0``, ``g_i > 0`` at
``+1``, ``g_i < 0`` at ``-1``) is taken: the true pattern's violation is round-off, so no
threshold is needed,
and in degenerate rows (a free thruster exactly at its limit, a zero multiplier) every
tying pattern gives the same point. The result is the BVLS one (scipy's ``lsq_linear``,
kept as :meth:`Allocator.allocate_bvls`, the reference) to round-off (tested on random and
degenerate rows); each row's result does not depend on the batch it is in (elementwise
products, no BLAS reduction whose rounding depends on the batch; tested bitwise). Beyond
:data:`MAX_ENUM_THRUSTERS` thrusters (``3^n`` patterns) the per-row BVLS is used.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field

import numpy as np

from .vessel import Thrusters

REGULARIZATION = 1e-6
MAX_ENUM_THRUSTERS = 7
"""Largest thruster count solved by active-set enumeration (3^7 = 2187 patterns)."""
ROW_BLOCK = 16
"""Rows solved per block by :meth:`Allocator.solve_box`."""


@dataclass(frozen=True)
class _ActiveSets:
    """Per-pattern affine maps of the scaled box problem (see the module docstring)."""

    G: np.ndarray   # (P, n, 3): x = G w + c
    c: np.ndarray   # (P, n)
    H: np.ndarray   # (P, n, 3): g = H w + e (gradient, scaled by 1/|A|^2)
    e: np.ndarray   # (P, n)
    sign: np.ndarray  # (P, n): 0 free, +1 / -1 fixed at that bound
    # pattern-last layouts, so that reductions over thrusters run over contiguous rows:
    free: np.ndarray = field(init=False)   # (n, P): 1.0 where free
    signT: np.ndarray = field(init=False)  # (n, P)
    GH: np.ndarray = field(init=False)     # (3, 2n * P): [G | H] for one product w @ GH
    ce: np.ndarray = field(init=False)     # (2n, P): [c | e]

    def __post_init__(self):
        P, n = self.sign.shape
        GH = np.concatenate([self.G, self.H], axis=1)       # (P, 2n, 3)
        object.__setattr__(self, "free", np.ascontiguousarray((self.sign == 0).T * 1.0))
        object.__setattr__(self, "signT", np.ascontiguousarray(self.sign.T))
        object.__setattr__(self, "GH", np.ascontiguousarray(GH.transpose(2, 1, 0)
                                                            .reshape(3, 2 * n * P)))
        object.__setattr__(self, "ce", np.ascontiguousarray(
            np.concatenate([self.c, self.e], axis=1).T))


def _active_sets(A: np.ndarray, n: int) -> _ActiveSets:
    """The pattern maps of ``A``, computed once per distinct matrix (3^n pseudo-inverses,
    ~40 ms for 6 thrusters: every loop and envelope build of a sweep reuses them)."""
    A = np.ascontiguousarray(A, float)
    return _active_sets_of(A.tobytes(), A.shape, n)


@functools.lru_cache(maxsize=16)
def _active_sets_of(raw: bytes, shape: tuple, n: int) -> _ActiveSets:
    A = np.frombuffer(raw, float).reshape(shape)
    m = A.shape[0]
    B0 = np.zeros((m, 3))
    B0[:3, :3] = np.eye(3)
    scale = 1.0 / np.linalg.norm(A, 2) ** 2
    pats = np.array(list(itertools.product((0.0, 1.0, -1.0), repeat=n)))
    P = len(pats)
    G, c = np.zeros((P, n, 3)), np.zeros((P, n))
    for k, p in enumerate(pats):
        F = np.flatnonzero(p == 0)
        c[k] = p
        if F.size:
            Ap = np.linalg.pinv(A[:, F])
            G[k][F] = Ap @ B0
            c[k][F] = -Ap @ (A @ p)   # p is zero on F: A p = A_X x_X
    R = np.einsum("ij,pjk->pik", A, G) - B0          # residual map r = R w + d
    d = np.einsum("ij,pj->pi", A, c)
    H = scale * np.einsum("ji,pjk->pik", A, R)
    e = scale * np.einsum("ji,pj->pi", A, d)
    sets = _ActiveSets(G=G, c=c, H=H, e=e, sign=pats)
    for a in vars(sets).values():  # shared between allocators: read-only
        a.flags.writeable = False
    return sets


@dataclass(frozen=True)
class Allocator:
    thrusters: Thrusters
    tau_max: np.ndarray
    T_pinv: np.ndarray = field(init=False, repr=False)
    f_max: np.ndarray = field(init=False, repr=False)
    A: np.ndarray = field(init=False, repr=False)
    """Scaled least-squares matrix (3 + n, n): ``[Wt T diag(f_max); sqrt(lambda) I]``."""
    _sets: list = field(init=False, repr=False, compare=False)
    """Memo of :attr:`sets` (empty until first used)."""

    def __post_init__(self):
        T = self.thrusters.T
        fmax = np.asarray(self.thrusters.f_max, float)
        Wt = 1.0 / np.asarray(self.tau_max, float)
        A = np.vstack([(T * Wt[:, None]) * fmax[None, :],
                       np.sqrt(REGULARIZATION) * np.eye(T.shape[1])])
        object.__setattr__(self, "T_pinv", np.linalg.pinv(T))
        object.__setattr__(self, "f_max", fmax)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "_sets", [])

    @property
    def sets(self) -> _ActiveSets | None:
        """The active-set maps of :attr:`A` (None above :data:`MAX_ENUM_THRUSTERS`),
        computed when a limit first binds, not when the allocator is built: a run that
        never saturates does not pay the 3^n pseudo-inverses (~20 ms, issue 16)."""
        if not self._sets:
            n = self.thrusters.T.shape[1]
            self._sets.append(_active_sets(self.A, n) if n <= MAX_ENUM_THRUSTERS else None)
        return self._sets[0]

    def allocate_bvls(self, tau: np.ndarray) -> np.ndarray:
        """The reference: scipy's BVLS on the box problem, one row ``tau`` (3,) -> (n,) [N]."""
        from scipy.optimize import lsq_linear  # only on the slow path: a costly import

        fmax = self.f_max
        T = self.thrusters.T
        Wt = 1.0 / self.tau_max
        A = np.vstack([T * Wt[:, None], np.sqrt(REGULARIZATION) * np.diag(1.0 / fmax)])
        b = np.concatenate([tau * Wt, np.zeros(T.shape[1])])
        sol = lsq_linear(A, b, bounds=(-fmax, fmax), method="bvls", tol=1e-14)
        return np.clip(sol.x, -fmax, fmax)

    def solve_box(self, tau: np.ndarray) -> np.ndarray:
        """The exact box-constrained solution for every row of ``tau`` (k, 3) [N, N, N m]
        -> (k, n) [N], whether or not the pseudo-inverse is inside the limits."""
        tau = np.atleast_2d(np.asarray(tau, float))
        if self.sets is None:
            return np.array([self.allocate_bvls(t) for t in tau]).reshape(len(tau), -1)
        if len(tau) > ROW_BLOCK:  # keep the (rows, 3^n, 2n) temporaries in cache
            return np.concatenate([self.solve_box(tau[i:i + ROW_BLOCK])
                                   for i in range(0, len(tau), ROW_BLOCK)])
        s = self.sets
        P, n = s.sign.shape
        w = tau / self.tau_max
        # candidates and gradients, by elementwise products (a BLAS product's rounding
        # would depend on the batch)
        z = (w[:, 0, None] * s.GH[0] + w[:, 1, None] * s.GH[1]
             + w[:, 2, None] * s.GH[2]).reshape(len(tau), 2 * n, P) + s.ce
        x, g = z[:, :n], z[:, n:]
        # KKT violation of each candidate: |x| - 1 where free, sign * g where fixed (the
        # other term is exactly zero there: |x| = 1 on a fixed thruster, sign 0 on a free one)
        viol = np.abs(x) * s.free - s.free + s.signT * g
        k = np.argmin(viol.max(axis=1), axis=1)
        xs = x[np.arange(len(tau)), :, k]
        return np.clip(xs, -1.0, 1.0) * self.f_max

    def allocate(self, tau: np.ndarray) -> np.ndarray:
        """Thrusts ``f`` [N] for a generalized force ``tau`` (3,) [N, N, N m]."""
        f = self.T_pinv @ tau
        if np.all(np.abs(f) <= self.f_max):
            return f
        return self.solve_box(tau[None])[0]

    def allocate_many(self, tau: np.ndarray) -> np.ndarray:
        """Vectorized over rows of ``tau`` (n, 3) -> (n, n_thrusters): the pseudo-inverse
        for every row, one batched exact solve for the finite rows out of limits
        (non-finite rows keep the pseudo-inverse's non-finite value)."""
        f = tau @ self.T_pinv.T
        bad = np.flatnonzero(np.any(np.abs(f) > self.f_max, axis=-1)
                             & np.all(np.isfinite(tau), axis=-1))
        if bad.size:
            f[bad] = self.solve_box(tau[bad])
        return f

    def saturated(self, f: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
        """True where any thruster is at its limit."""
        return np.any(np.abs(f) >= self.f_max * (1 - rtol), axis=-1)
