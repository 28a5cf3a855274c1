"""Body-frame force-bias observer: integral action of the current law's velocity loop
(docs/theory.md sec. 9.11).

The law's own model is ``M nu' = tau_cmd - D(u) nu`` (the design model, ``D`` at the
measured surge speed). A force ``f`` [N, N, N m] it does not know (model errors, the truth
plant's Coriolis remainder, a constant push) enters as ``nu' = M^-1 (tau_cmd - D(u) nu) +
b``, ``b = M^-1 f`` [m/s^2, m/s^2, rad/s^2]. The observer (states in the units of ``nu``
and ``nu'``, so that the integrator's tolerances mean the same for them as for ``nu``)

    nu_hat' = M^-1 (tau_cmd - D(u) nu) + b_hat + l1 (nu - nu_hat),
    b_hat'  = l2 (nu - nu_hat)

has, with ``e = nu - nu_hat`` and ``g = b - b_hat``, the error system ``e' = g - l1 e``,
``g' = b' - l2 e``: per body axis the same linear 2 x 2 system ``A_b = [[-l1, 1], [-l2,
0]]`` as the current observer's, independent of the controller and the path. The law
subtracts ``S(M b_hat)``, with ``S`` a per-axis smooth saturation of the force (identity
on ``|f_i| <= f0_i``, below ``f1_i = 1.2 f0_i``), nonexpansive towards every bias it
covers: ``|f_i - S_i(f_hat_i)| <= |f_i - f_hat_i|`` for ``|f_i| <= f0_i``
(``f_hat = M b_hat``).

Every function is vectorized over leading axes. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STATE_NAMES = ("nu_hat_u", "nu_hat_v", "nu_hat_r", "b_hat_u", "b_hat_v", "b_hat_r")
"""The bias observer's states ``[nu_hat, b_hat]`` [m/s, m/s, rad/s, m/s^2, m/s^2, rad/s^2]
(``f_hat = M b_hat`` is the force estimate)."""


def _mv(A, x):
    return np.einsum("...ij,...j->...i", A, x)


@dataclass(frozen=True)
class BiasObserver:
    """Force-bias observer ``nu_hat' = M^-1 (tau_cmd - D(u) nu) + b_hat + l1 e``,
    ``b_hat' = l2 e`` (``e = nu - nu_hat``) and the saturation ``S`` of the force estimate
    ``M b_hat`` the law subtracts."""

    l1: float
    """[1/s]."""
    l2: float
    """[1/s^2]."""
    f0: tuple[float, float, float]
    """Largest bias covered per axis [N, N, N m] (``force_max tau_max``)."""
    enabled: bool = True
    """False: rates zero (the states stay at their initial values, ``b_hat = 0``)."""

    @classmethod
    def from_spec(cls, spec, tau_max) -> BiasObserver:
        """From ``design.bias_observer`` and the capacity ``tau_max`` (3,)."""
        w, z = spec.bandwidth, spec.zeta
        fx, fy, fn = (float(v) for v in spec.force_max * np.asarray(tau_max, float))
        return cls(2.0 * z * w, w * w, (fx, fy, fn), bool(spec.enabled))

    @property
    def f1(self) -> np.ndarray:
        """Bound of the saturated estimate per axis, ``1.2 f0`` [N, N, N m]."""
        return 1.2 * np.asarray(self.f0, float)

    @property
    def A(self) -> np.ndarray:
        """``A_b = [[-l1, 1], [-l2, 0]]`` of the error ``(e_i, g_i)`` per axis."""
        return np.array([[-self.l1, 1.0], [-self.l2, 0.0]])

    @property
    def P(self) -> np.ndarray:
        """``P_b`` with ``P_b A_b + A_b^T P_b = -I``."""
        from scipy.linalg import solve_continuous_lyapunov

        return solve_continuous_lyapunov(self.A.T, -np.eye(2))

    def saturate(self, f_hat):
        """``S(f_hat)`` (..., 3) [N, N, N m]: per axis ``f`` for ``|f| <= f0``,
        ``sign(f) (f0 + (f1 - f0) tanh((|f| - f0)/(f1 - f0)))`` beyond; C^2, slope in
        (0, 1], ``|S_i| < f1_i``."""
        f_hat = np.asarray(f_hat, float)
        f0 = np.asarray(self.f0, float)
        w = 0.2 * f0
        a = np.abs(f_hat)
        out = np.where(a > f0, f0 + w * np.tanh((a - f0) / w), a)
        return np.sign(f_hat) * out

    def rates(self, vessel, nu, nu_hat, b_hat, tau_cmd):
        """``(nu_hat_dot, b_hat_dot)`` (..., 3) each, on the law's model ``vessel``
        (``M``, ``D(u)`` at the measured surge speed, nominal uncertain scalars)."""
        nu = np.asarray(nu, float)
        e = nu - nu_hat
        if not self.enabled:
            return 0.0 * e, 0.0 * e
        acc = _mv(vessel.Minv, tau_cmd - _mv(vessel.D(nu[..., 0]), nu))
        return acc + b_hat + self.l1 * e, self.l2 * e

    @staticmethod
    def error(nu, nu_hat, b_hat, b=0.0):
        """``(e, g)`` (..., 3) each: ``e = nu - nu_hat``, ``g = b - b_hat`` for the true
        bias ``b = M^-1 f`` (default 0: the nominal model)."""
        return np.asarray(nu, float) - nu_hat, b - np.asarray(b_hat, float)

    def energy(self, e, g, e_dot, g_dot):
        """``(W_b, W_b_dot)``: ``W_b = sum_i (e_i, g_i) P_b (e_i, g_i)^T`` and its rate
        along the given motion; ``W_b_dot = -|(e, g)|^2`` for a constant bias."""
        P = self.P
        W = np.sum(P[0, 0] * e * e + 2 * P[0, 1] * e * g + P[1, 1] * g * g, -1)
        Wd = 2 * np.sum(P[0, 0] * e * e_dot + P[0, 1] * (e_dot * g + e * g_dot)
                        + P[1, 1] * g * g_dot, -1)
        return W, Wd


def coupling_constant(ctrl, bias: BiasObserver) -> float:
    """``a_b`` with ``|2 mu z^T P M^-1 (f - S(f_hat))| <= a_b Z |g|`` (``Z = |P^1/2 z|``,
    ``f_hat = M b_hat``, ``g = M^-1 (f - f_hat)``, ``|f_i| <= f0_i``):
    ``a_b = 2 mu |P^1/2 M^-1 Ds| |Ds^-1 M|`` with the scaling ``Ds = diag(f0)`` (spectral
    norms; componentwise nonexpansiveness of ``S`` holds in every ``Ds``-weighted norm)."""
    ves = ctrl.vessel
    w, U = np.linalg.eigh(ctrl.P)
    Ph = U @ np.diag(w**0.5) @ U.T
    Ds = np.diag(np.asarray(bias.f0, float))
    return float(2.0 * ctrl.mu * np.linalg.norm(Ph @ ves.Minv @ Ds, 2)
                 * np.linalg.norm(np.linalg.inv(Ds) @ ves.M, 2))


def beta_b_min(rc, k2: float, beta: float, a_b: float) -> float:
    """Smallest weight of the bias term for which ``V_T' = V1 + beta W_o + beta_b W_b``
    decreases on the region (docs/theory.md sec. 9.11): ``V_T'_dot <= -w^T M4 w``,
    ``w = (X, Z, |xi|, |xi_b|)``; with ``beta`` above ``beta_min`` (sec. 9.5) the Schur
    complement ``S = diag(b1, lam) - v v^T/beta``, ``v = ((a_x + a_q k2)/2, a_z/2)``, is
    positive definite and ``M4 > 0`` iff ``beta_b > a_b^2 / (4 (S_22 - S_12^2/S_11))``.
    ``rc``: :class:`pfctl.current.RegionConstants`; inf if ``beta`` is too small."""
    ax = (rc.a_x + rc.a_q * k2) / 2.0
    az = rc.a_z / 2.0
    s11 = rc.b1 - ax * ax / beta
    s22 = rc.lam - az * az / beta
    s12 = -ax * az / beta
    if s11 <= 0:
        return float("inf")
    avail = s22 - s12 * s12 / s11
    return float("inf") if avail <= 0 else float(a_b * a_b / (4.0 * avail))
