"""Thrust allocation: ``tau = T f`` with ``|f_i| <= f_max_i`` (Fossen 2011, sec. 12.3).

Fast path: the minimum-norm solution ``f = T^+ tau`` (one 6x3 product), exact whenever it
lies inside the limits. Otherwise the box-constrained least-squares problem
``min |Wt (T f - tau)|^2`` over ``|f| <= f_max`` is solved exactly (scipy's BVLS), with
``Wt = diag(1/tau_max)`` so that surge, sway and yaw errors are weighed as fractions of
capacity; a tiny ``lambda |f/f_max|^2`` term picks the smallest-effort solution among
equals. Why a fast path of our own: the right-hand side calls this thousands of times per
run and BVLS costs a millisecond; when the force is feasible the two agree (tested).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from .vessel import Thrusters

REGULARIZATION = 1e-6


@dataclass(frozen=True)
class Allocator:
    thrusters: Thrusters
    tau_max: np.ndarray
    T_pinv: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "T_pinv", np.linalg.pinv(self.thrusters.T))

    def allocate(self, tau: np.ndarray) -> np.ndarray:
        """Thrusts ``f`` [N] for a generalized force ``tau`` (3,) [N, N, N m]."""
        fmax = self.thrusters.f_max
        f = self.T_pinv @ tau
        if np.all(np.abs(f) <= fmax):
            return f
        from scipy.optimize import lsq_linear  # only on the slow path: a costly import

        T = self.thrusters.T
        Wt = 1.0 / self.tau_max
        A = np.vstack([T * Wt[:, None], np.sqrt(REGULARIZATION) * np.diag(1.0 / fmax)])
        b = np.concatenate([tau * Wt, np.zeros(T.shape[1])])
        sol = lsq_linear(A, b, bounds=(-fmax, fmax), method="bvls")
        return np.clip(sol.x, -fmax, fmax)

    def allocate_many(self, tau: np.ndarray) -> np.ndarray:
        """Vectorized over rows of ``tau`` (n, 3) -> (n, n_thrusters)."""
        f = tau @ self.T_pinv.T
        bad = np.any(np.abs(f) > self.thrusters.f_max, axis=1)
        for i in np.flatnonzero(bad):
            f[i] = self.allocate(tau[i])
        return f

    def saturated(self, f: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
        """True where any thruster is at its limit."""
        return np.any(np.abs(f) >= self.thrusters.f_max * (1 - rtol), axis=-1)
