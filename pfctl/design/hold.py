"""Zero-order holds of linear systems: ``(Phi, Gamma) = (e^{A tau}, int_0^tau e^{A s} ds B)``
for one matrix or a stack (docs/theory.md sec. 10.5), used by :mod:`pfctl.design.sampled`.
No I/O; ``tau`` [s].
"""

from __future__ import annotations

import numpy as np


def hold_blocks(A: np.ndarray, B: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gamma) = (e^{A tau}, int_0^tau e^{A s} ds B)`` from one exponential.

    ``expm([[A, B], [0, 0]] tau) = [[Phi, Gamma], [0, I]]`` (Van Loan). ``A`` (..., n, n),
    ``B`` (..., n, m) (leading axes broadcast; scipy's ``expm`` works on the stack),
    ``tau`` [s] >= 0. For stacks, :func:`hold_factory` is faster.
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    n, m = B.shape[-2:]
    lead = np.broadcast_shapes(A.shape[:-2], B.shape[:-2])
    G = np.zeros(lead + (n + m, n + m))
    G[..., :n, :n] = A
    G[..., :n, n:] = B
    from scipy.linalg import expm  # only the fallback of hold_factory (a costly import)

    E = expm(G * tau)
    return E[..., :n, :n], E[..., :n, n:]


EIG_COND_MAX = 1e6
"""Largest condition number of the eigenvector matrix for which :func:`hold_factory`
uses the eigendecomposition (rounding error ``~ cond * eps``); beyond it, Van Loan."""


def hold_factory(A: np.ndarray, B: np.ndarray):
    """``hold(tau) -> (Phi, Gamma)`` of :func:`hold_blocks` for ``A`` (n, n) or a stack
    (N, n, n), ``B`` (N, n, m) or (n, m), from one eigendecomposition reused for every ``tau``.

    ``A = V diag(l) V^-1`` gives ``Phi(t) = V diag(e^{l t}) V^-1`` and ``Gamma(t) =
    V diag((e^{l t} - 1)/l) V^-1 B`` (``t (1 + l t/2)`` where ``|l t| < 1e-8``), exact
    for diagonalizable ``A`` (the real part is taken: complex pairs cancel). If some
    ``V`` has condition number above :data:`EIG_COND_MAX` (nearly defective ``A``) the
    factory falls back to :func:`hold_blocks` for the whole stack (the condition number is
    bounded from above by ``|V|_F |V^-1|_F``, so the test is conservative).
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    if A.ndim == 2:
        one = hold_factory(A[None], B)
        return lambda tau: tuple(x[0] for x in one(tau))
    lam, V = np.linalg.eig(A)
    if not np.all(np.isfinite(lam)):
        return lambda tau: hold_blocks(A, B, tau)
    try:
        Vi = np.linalg.inv(V)
    except np.linalg.LinAlgError:
        return lambda tau: hold_blocks(A, B, tau)
    # cond_2(V) <= |V|_F |V^-1|_F: an upper bound from the inverse needed anyway (the
    # SVD of np.linalg.cond cost as much as the eigendecomposition)
    with np.errstate(over="ignore", invalid="ignore"):  # a near-defective A: inf, Van Loan
        cond = np.linalg.norm(V, axis=(-2, -1)) * np.linalg.norm(Vi, axis=(-2, -1))
    if not np.all(np.isfinite(cond)) or cond.max() > EIG_COND_MAX:
        return lambda tau: hold_blocks(A, B, tau)
    ViB = Vi @ B

    def hold(tau):
        lt = lam * tau
        e = np.exp(lt)
        small = np.abs(lt) < 1e-8
        g = np.where(small, tau * (1 + 0.5 * lt), np.expm1(lt) / np.where(small, 1.0, lam))
        return ((V * e[..., None, :]) @ Vi).real, ((V * g[..., None, :]) @ ViB).real

    return hold
