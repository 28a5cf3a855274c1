"""Maxima over a parameter grid of spectral norms, with the exact norms computed only where
they can decide the maximum (docs/theory.md sec. 10.5). Used by
:func:`pfctl.design.sampled.check`; no I/O.

The certificate of :mod:`pfctl.design.sampled` needs ``max_j |M_j|_2`` over a stack of
small matrices on the ``p`` grid (and the maximum of a cover built from such norms), not
every norm. The exact norm (:func:`norm2`, a symmetric eigenvalue problem per matrix) is
what costs; the triangle inequality gives a rigorous upper bound from a neighbour whose
norm is known, ``|M_j|_2 <= |M_c|_2 + |M_j - M_c|_F``, at the price of a Frobenius norm.
:class:`LazyNorms` computes the norms exactly on every :data:`COARSE_STEP`-th row and
bounds the others from their two coarse neighbours; :func:`line_maxima` then computes
exactly every row (and every interval of the cover) whose upper bound reaches the largest
exact value found, less a relative :data:`SLACK`. Rows left out are below the maximum by
more than the slack (far above rounding), so the maxima are the very floats a computation
of every norm gives (``tests/test_sampled_scan.py`` compares them bit for bit). That holds
for finite norms in the normal floating-point range: where ``M^T M`` is subnormal (norms
below ~1e-154) its rounding is coarser than the slack and the maxima can differ by ~3e-10
relative. A non-finite norm (nan, inf) is never left out: the maxima are then not finite
and :func:`pfctl.design.sampled.check` certifies nothing.
"""

from __future__ import annotations

import numpy as np

from .polytope import distinct

COARSE_STEP = 25
"""Every how many rows the norm is computed exactly before the others are bounded."""
SLACK = 1e-9
"""Relative margin by which an upper bound must stay below the maximum found for its row
to be left out (rounding of the bounds and of LAPACK's eigenvalues is ~1e-15)."""


def norm2(M: np.ndarray) -> np.ndarray:
    """Spectral norms of a stack (..., n, k): ``sqrt(lambda_max(M^T M))`` (a symmetric
    eigenvalue problem, faster than the SVD of ``np.linalg.norm(M, 2)``); ``nan`` where
    ``M^T M`` is not finite (LAPACK would refuse the whole stack)."""
    G = np.swapaxes(M, -1, -2) @ M
    if np.isfinite(G).all():
        return np.sqrt(np.maximum(np.linalg.eigvalsh(G)[..., -1], 0.0))
    ok = np.isfinite(G).all(axis=(-2, -1))
    out = np.full(ok.shape, np.nan)
    out[ok] = np.sqrt(np.maximum(np.linalg.eigvalsh(G[ok])[..., -1], 0.0))
    return out


def _frobenius(D: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ijk,ijk->i", D, D))


class LazyNorms:
    """Spectral norms of a stack ``M`` (n, k, l): exact ones on demand (:meth:`fill`,
    cached in ``val`` where ``done``; a computed norm may itself be ``nan``), and ``up``,
    an upper bound of every row's norm from the exact norms of the coarse rows on either
    side (exact where known; ``nan`` or ``inf`` where a norm involved is not finite)."""

    def __init__(self, M: np.ndarray, step: int = COARSE_STEP):
        self.M = M
        n = M.shape[0]
        self.val = np.full(n, np.nan)
        self.done = np.zeros(n, bool)
        coarse = distinct(np.r_[np.arange(0, n, step), n - 1], int)
        self.fill(coarse)
        pos = np.searchsorted(coarse, np.arange(n))  # coarse[pos] >= j
        right = coarse[np.minimum(pos, coarse.size - 1)]
        left = coarse[np.maximum(pos - 1, 0)]
        up = np.minimum(self.val[left] + _frobenius(M - M[left]),
                        self.val[right] + _frobenius(M - M[right]))
        self.up = np.where(self.done, self.val, up)

    def fill(self, idx) -> np.ndarray:
        """The exact norms of rows ``idx`` (computed once)."""
        idx = np.asarray(idx, int)
        need = distinct(idx[~self.done[idx]], int)
        if need.size:
            self.val[need] = norm2(self.M[need])
            self.done[need] = True
        return self.val[idx]

    def finite(self) -> bool:
        """Whether every row's bound ``up`` is finite (else a norm is nan or inf, or
        bounded by one that is)."""
        return bool(np.isfinite(self.up).all())


def _keep(up: np.ndarray, best: float) -> np.ndarray:
    """Rows whose upper bound reaches ``best`` less the slack."""
    return np.flatnonzero(up >= best - SLACK * abs(best))


def line_maxima(Ms: np.ndarray, Ml: np.ndarray | None, Mh: np.ndarray | None,
                extra: np.ndarray | None, step: int = COARSE_STEP) -> tuple:
    """``(rho_max, j_max, cover_max)`` on one grid line.

    ``rho_j = |Ms_j|_2`` (n rows), ``j_max`` the first row of the largest; the cover of
    interval ``i`` is ``(max(rho_i, |Ml_i|) + max(rho_{i+1}, |Mh_i|))/2 + extra_i``
    (``Ml``, ``Mh`` (n - 1) rows; None: the grid's own norms, ``(rho_i + rho_{i+1})/2 +
    extra_i``); ``extra`` None: no intervals (``cover_max`` = -inf). Equal to the maxima
    of every norm computed (:func:`norm2`), bit for bit, for finite norms in the normal
    floating-point range (module docstring). Where a norm or ``extra`` is not finite,
    ``rho_max`` or ``cover_max`` is not finite (``nan`` or ``inf``): never dropped.
    """
    n = Ms.shape[0]
    if extra is None or n <= 4 * step:  # too few rows to gain: every norm
        rho = norm2(Ms)
        cmax = -np.inf
        if extra is not None:
            r_lo, r_hi = rho[:-1], rho[1:]
            if Ml is not None:
                r_lo, r_hi = np.maximum(r_lo, norm2(Ml)), np.maximum(r_hi, norm2(Mh))
            cmax = float((0.5 * (r_lo + r_hi) + extra).max())
        j = int(np.argmax(rho))
        return float(rho[j]), j, cmax
    R = LazyNorms(Ms, step)
    L, H = (LazyNorms(Ml, step), LazyNorms(Mh, step)) if Ml is not None else (None, None)
    if not (R.finite() and np.isfinite(extra).all()
            and (L is None or (L.finite() and H is not None and H.finite()))):
        return float("nan"), 0, float("nan")  # a norm not finite: nothing is certified

    def cover(i):  # exact, on intervals i
        r_lo, r_hi = R.fill(i), R.fill(i + 1)
        if L is not None and H is not None:
            r_lo, r_hi = np.maximum(r_lo, L.fill(i)), np.maximum(r_hi, H.fill(i))
        return 0.5 * (r_lo + r_hi) + extra[i]

    u_lo, u_hi = R.up[:-1], R.up[1:]
    if L is not None and H is not None:
        u_lo, u_hi = np.maximum(u_lo, L.up), np.maximum(u_hi, H.up)
    up = 0.5 * (u_lo + u_hi) + extra
    first = distinct(np.r_[np.arange(0, n - 1, step), np.argmax(up)], int)
    cmax = float(cover(first).max())
    keep = _keep(up, cmax)
    if keep.size:
        cmax = max(cmax, float(cover(keep).max()))
    R.fill(_keep(R.up, float(R.val[R.done].max())))
    rho = np.where(R.done, R.val, -np.inf)
    j = int(np.argmax(rho))
    return float(rho[j]), j, cmax
