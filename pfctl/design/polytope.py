"""Vertex matrices, scaling and certificate rechecks (numpy only).

The velocity error ``z`` is scaled as ``nu = S nu_s`` with ``S = diag(1, 1, 1/l)``
(``l`` the vessel's reference length), and the input as ``u = N u_n`` with ``N`` the
force capacity: the SI matrices span nine decades, the scaled ones two. A certificate is
always rechecked in SI (docs/theory.md sec. 5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control import interpolate_W  # noqa: F401 - moved to pfctl.control, re-exported
from ..vessel import Vessel


@dataclass(frozen=True)
class Polytope:
    """The uncertain velocity dynamics at the corners of the parameter box.

    ``theta`` rows are ``[p, q_1, ...]``; ``M[j]``, ``D[j]`` the corner matrices (affine in
    theta), ``A[j] = -M[j]^-1 D[j]`` and ``B[j] = M[j]^-1 B_u``; ``p_index[j]`` is 0 at
    ``p_min`` and 1 at ``p_max`` (the gain W depends on the measured p only).
    ``descriptor``: some ``q`` enters ``M``, so ``A`` is not affine in theta and the design
    works on ``M z' = (-D + B_u K) z`` instead (docs/theory.md sec. 5.8).
    """

    theta: np.ndarray
    M: np.ndarray
    D: np.ndarray
    A: np.ndarray
    B: np.ndarray
    B_u: np.ndarray
    p_min: float
    p_max: float
    p_index: np.ndarray
    S: np.ndarray
    N: np.ndarray
    descriptor: bool = False

    def scaled(self):
        """``(A_s, B_s)`` with ``A_s = S^-1 A S``, ``B_s = S^-1 B N`` (per corner)."""
        Si = np.linalg.inv(self.S)
        return Si @ self.A @ self.S, Si @ self.B @ self.N

    def scaled_descriptor(self):
        """``(E_s, D_s)`` with ``E_s = R M S``, ``D_s = R D S``, ``R = (B_u N)^-1``.

        In these units the input matrix is the identity: ``E_s z_s' = (-D_s + K_s) z_s``
        with ``K_s = N^-1 K S``, and ``E_s^-1 (-D_s + K_s) = S^-1 (A + B K) S``.
        """
        R = np.linalg.inv(self.B_u @ self.N)
        return R @ self.M @ self.S, R @ self.D @ self.S


def polytope(vessel: Vessel, p_min: float, p_max: float) -> Polytope:
    theta = vessel.vertices(p_min, p_max)
    M = vessel.M_at(theta)
    D = vessel.D_at(theta)
    A = vessel.A_at(theta)
    B = vessel.B_at(theta)
    S = np.diag([1.0, 1.0, 1.0 / vessel.length])
    N = np.diag(np.abs(np.linalg.inv(vessel.B_u)) @ vessel.tau_max)
    p_index = (theta[:, 0] >= p_max).astype(int)
    return Polytope(theta, M, D, A, B, vessel.B_u, p_min, p_max, p_index, S, N,
                    descriptor=vessel.inertia_uncertain)


def distinct(values, dtype=float) -> np.ndarray:
    """``np.unique`` of a 1-d array of ``dtype`` (sorted distinct values, the same numbers)
    without its ``numpy.ma`` import (~7 ms of ``pfctl design``)."""
    v = np.sort(np.asarray(values, dtype).ravel())
    return v[np.concatenate(([True], v[1:] != v[:-1]))] if v.size else v


def sym(X):
    return 0.5 * (X + np.swapaxes(X, -1, -2))


def decay_certified(F: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Largest ``alpha`` with ``F^T P + P F <= -2 alpha P``, for each F in a stack [1/s].

    ``-lambda_max(P^-1/2 (F^T P + P F) P^-1/2) / 2``; invariant under state scaling.
    """
    w, U = np.linalg.eigh(sym(P))
    if w.min() <= 0:
        return np.full(F.shape[:-2], -np.inf)
    Ph = U @ np.diag(w**-0.5) @ U.T
    Q = Ph @ (np.swapaxes(F, -1, -2) @ P + P @ F) @ Ph
    return -0.5 * np.linalg.eigvalsh(sym(Q))[..., -1]


def c3_margin(Kz, P, F, b1, b2, b3, mu) -> np.ndarray:
    """Smallest eigenvalue of the C.3 matrix for each F in a stack, scale-normalized.

    ``[[b1 Kz - b3^2 I, c mu P F], [c mu F^T P, I]]``, ``c = sqrt(1 + b2^2)``. The
    congruence ``diag(I/sqrt(s), I)``, ``s = max(1, |b1 Kz - b3^2 I|)``, keeps the sign of
    every eigenvalue and brings the blocks to one scale. Positive: C.3 holds for that F.
    """
    F = np.asarray(F, float).reshape(-1, 3, 3)
    c = np.sqrt(1.0 + b2**2)
    top = b1 * np.asarray(Kz, float) - b3**2 * np.eye(3)
    s = max(float(np.abs(top).max()), 1.0)
    n = F.shape[0]
    Mbig = np.zeros((n, 6, 6))
    Mbig[:, :3, :3] = top / s
    off = c * mu * (P @ F) / np.sqrt(s)
    Mbig[:, :3, 3:] = off
    Mbig[:, 3:, :3] = np.swapaxes(off, -1, -2)
    Mbig[:, 3:, 3:] = np.eye(3)
    return np.linalg.eigvalsh(sym(Mbig))[:, 0]


def descriptor_c2_matrix(E, D, Y, W, X3, X4, alpha) -> np.ndarray:
    """The symmetric 6x6 matrix of ``lmi.solve_c2_descriptor`` at one corner (scaled units).

    Negative definite: C.2 with decay ``alpha`` holds there (docs/theory.md sec. 5.8).
    """
    L = np.block([[X3, X4], [(-D + alpha * E) @ Y + W - E @ X3, -E @ X4]])
    return L + L.T


def descriptor_c3_matrix(Kt, Lam, E_s, G_s, P_s, S2, a, b1, b2, b3, mu) -> np.ndarray:
    """The symmetric 9x9 matrix of C.3 in descriptor form at one corner (numpy).

    ``[[b1 Kt - a^2 b3^2 S^2, 0, a c mu P_s], [0, S^2, 0], [a c mu P_s, 0, 0]]
    + He(Lam [0, -G_s, E_s])``, ``c = sqrt(1 + b2^2)``; positive definite implies C.3 at
    that corner's ``F = M^-1 G`` (Finsler's lemma; docs/theory.md sec. 5.8).
    """
    c = np.sqrt(1.0 + b2**2)
    Z = np.zeros((3, 3))
    Q = np.block([[b1 * Kt - a**2 * b3**2 * S2, Z, a * c * mu * P_s],
                  [Z, S2, Z],
                  [a * c * mu * P_s, Z, Z]])
    L = Lam @ np.hstack([Z, -G_s, E_s])
    return Q + L + L.T


def descriptor_c2_eigs(M, D, B_u, S, N, p_index, Y_s, W_ends_s, X3_s, X4_s,
                       alpha) -> np.ndarray:
    """Largest eigenvalue of the descriptor C.2 matrix at each corner (< 0: it holds).

    ``M``, ``D`` (n, 3, 3) in SI; ``Y_s``, ``W_ends_s``, ``X3_s``, ``X4_s`` scaled
    (sec. 5.1, 5.8). Used by the design's recheck and by ``verify`` on the stored file.
    """
    R = np.linalg.inv(B_u @ N)
    E_s, D_s = R @ M @ S, R @ D @ S
    return np.array([np.linalg.eigvalsh(descriptor_c2_matrix(
        E_s[j], D_s[j], Y_s, W_ends_s[i], X3_s[i], X4_s[i], alpha))[-1]
        for j, i in enumerate(p_index)])


def descriptor_c3_eigs(M, G, B_u, S, N, P, Kz, Lam, a, b1, b2, b3, mu) -> np.ndarray:
    """Smallest eigenvalue of the descriptor C.3 matrix at each corner (> 0: it holds).

    ``M``, ``G = -D + B_u K`` (n, 3, 3), ``P`` and ``Kz`` in SI; ``Lam`` and ``a`` as
    returned by ``lmi.solve_c3_descriptor``.
    """
    R = np.linalg.inv(B_u @ N)
    Kt = a**2 * S @ Kz @ S
    return np.array([np.linalg.eigvalsh(descriptor_c3_matrix(
        Kt, Lam, R @ Mj @ S, R @ Gj @ S, S @ P @ S, S @ S, a, b1, b2, b3, mu))[0]
        for Mj, Gj in zip(M, G)])
