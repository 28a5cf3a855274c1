"""Small Lyapunov equations in numpy (no scipy on the design path: importing
``scipy.linalg`` cost more than all of design's own Lyapunov solves). No I/O.

The equations are solved in Kronecker form, ``n^2`` unknowns, by one LU solve (backward
stable like the Schur methods of scipy for the sizes used here, ``n <= KRON_MAX``;
beyond it scipy's ``solve_*_lyapunov`` is imported and used).
"""

from __future__ import annotations

import numpy as np

KRON_MAX = 12
"""Largest ``n`` solved in Kronecker form (a ``144 x 144`` system); above, scipy."""


def discrete(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``X`` with ``A X A^T - X + Q = 0`` (scipy's ``solve_discrete_lyapunov(A, Q)``)."""
    A, Q = np.asarray(A, float), np.asarray(Q, float)
    n = A.shape[0]
    if n > KRON_MAX:
        from scipy.linalg import solve_discrete_lyapunov

        return solve_discrete_lyapunov(A, Q)
    # row-major vec: vec(A X A^T) = (A kron A) vec(X)
    return np.linalg.solve(np.eye(n * n) - np.kron(A, A), Q.ravel()).reshape(n, n)


def continuous(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``X`` with ``A X + X A^T = Q`` (scipy's ``solve_continuous_lyapunov(A, Q)``)."""
    A, Q = np.asarray(A, float), np.asarray(Q, float)
    n = A.shape[0]
    if n > KRON_MAX:
        from scipy.linalg import solve_continuous_lyapunov

        return solve_continuous_lyapunov(A, Q)
    eye = np.eye(n)
    # row-major vec: vec(A X) = (A kron I) vec(X), vec(X A^T) = (I kron A) vec(X)
    return np.linalg.solve(np.kron(A, eye) + np.kron(eye, A), Q.ravel()).reshape(n, n)
