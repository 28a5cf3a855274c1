"""Kinematic path-following law: Serret-Frenet errors, approach angle, virtual target.

Paper sec. 3.2-3.3, corrected (docs/theory.md sec. 3). Glossary:

- ``s`` arc length of the virtual target P [m]; ``s_dot`` its speed [m/s]
- ``s1, y1`` along-track and cross-track error of the vessel in the Serret-Frenet frame [m]
  (``y1 > 0``: vessel to starboard of the path)
- ``psi_f = psi - psi_c^lift(s) - 2 pi k0`` heading relative to the path tangent [rad]: the
  continuous lift of ``psi - psi_c`` (docs/theory.md sec. 3.5), ``k0`` the integer fixed at
  ``t = 0`` that puts ``psi_f(0)`` in ``[-pi, pi)``
- ``delta`` approach angle [rad]; ``e = psi_f - delta`` [rad]
- ``kappa`` path curvature [1/m]; ``u_d, v_d`` desired speeds [m/s],
  ``beta = atan2(v_d, u_d)``, ``V_d = |(u_d, v_d)|``
- ``V = s1^2/2 + y1^2/2 + e^2/(2 gamma)`` [m^2]

Every function takes plain numbers, numpy arrays or :class:`pfctl.ad.Dual` numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from . import ad
from .gnc import R as rotation  # noqa: F401 - re-exported (Fossen's vocabulary)
from .gnc import ssa

if TYPE_CHECKING:  # annotations only: no pydantic on the simulate path
    from .spec import GuidanceSpec


def path_errors(eta, s, path, k0=None):
    """Errors of the vessel at ``eta = (x, y, psi)`` relative to the target at ``s``.

    ``[s1, y1] = R(psi_c)^T (q - p(s))`` and the continuous heading error
    ``psi_f = psi - psi_c^lift(s) - 2 pi k0`` (no ``ssa``: docs/theory.md sec. 3.5), with
    ``psi`` the integrated (never wrapped) heading [rad], ``psi_c^lift``
    :meth:`pfctl.paths.Path.heading_lift` and ``k0`` the run's heading branch
    (:func:`heading_branch`, fixed at ``t = 0``; scalar or broadcast over ``s``). ``k0 =
    None``: a state on its own, outside a run, gets the wrapped ``ssa(psi - psi_c)``, which
    equals the lift with ``k0 = heading_branch(psi, s)``. Returns
    ``(s1, y1, psi_f, psi_c, kappa)``; works on arrays with eta of shape (..., 3).
    """
    eta = np.asarray(eta, dtype=float)
    p = path.point(s)
    psi_c = path.heading(s)
    dx, dy = eta[..., 0] - p[..., 0], eta[..., 1] - p[..., 1]
    c, sn = np.cos(psi_c), np.sin(psi_c)
    s1 = c * dx + sn * dy
    y1 = -sn * dx + c * dy
    if k0 is None:
        psi_f = ssa(eta[..., 2] - psi_c)
    else:
        # (a + pi) - pi: rounds exactly as ssa(a) = mod(a + pi, 2 pi) - pi did wherever no
        # wrap is crossed, so runs that never reach psi_f = +-pi are unchanged bit for bit
        a = eta[..., 2] - path.heading_lift(s) - 2.0 * np.pi * np.asarray(k0, float)
        psi_f = (a + np.pi) - np.pi
    return s1, y1, psi_f, psi_c, path.curvature(s)


def heading_branch(psi0, s0, path):
    """``k0 = floor((psi0 - psi_c^lift(s0) + pi) / (2 pi))``: the integer that puts the
    initial heading error ``psi0 - psi_c^lift(s0) - 2 pi k0`` in ``[-pi, pi)`` (it equals
    ``ssa(psi0 - psi_c(s0))`` there). ``psi0`` [rad], ``s0`` [m]; arrays broadcast."""
    a = np.asarray(psi0, float) - path.heading_lift(s0)
    return np.floor((a + np.pi) / (2.0 * np.pi))


@dataclass(frozen=True)
class KinematicLaw:
    """The virtual-target and yaw-rate law, with the unit-consistent ``V``.

    ``s_dot = K1 s1 + u_d cos psi_f - v_d sin psi_f``
    ``delta = -beta - asin(theta_a y1 / (|y1| + eps))`` (corrected; the paper's +asin with
    ``approach_sign='paper'``)
    ``r_d = kappa s_dot + delta_dot - K2 e - gamma y1 V_d sigma``,
    ``sigma = cos((psi_f + delta)/2 + beta) sinc(e/2)``
    """

    K1: float
    K2: float
    theta_a: float
    eps: float
    gamma: float
    u_d: float
    v_d: float
    sign: float = -1.0
    """-1: corrected approach angle; +1: the paper as printed."""

    @classmethod
    def from_spec(cls, g: GuidanceSpec) -> KinematicLaw:
        return cls(g.K1, g.K2, g.theta_a, g.eps, g.gamma, g.u_d, g.v_d,
                   -1.0 if g.approach_sign == "corrected" else 1.0)

    @property
    def beta(self) -> float:
        return float(np.arctan2(self.v_d, self.u_d))

    @property
    def V_d(self) -> float:
        return float(np.hypot(self.u_d, self.v_d))

    # ---- pieces -----------------------------------------------------------------
    def target_speed(self, s1, psi_f):
        """``s_dot`` [m/s] (virtual-target law)."""
        return self.K1 * s1 + self.u_d * ad.cos(psi_f) - self.v_d * ad.sin(psi_f)

    def delta(self, y1):
        """Approach angle ``delta(y1)`` [rad]."""
        a = self.theta_a * y1 / (ad.absolute(y1) + self.eps)
        return -self.beta + self.sign * ad.arcsin(a)

    def ddelta_dy1(self, y1):
        """``d delta / d y1`` [rad/m]."""
        d = ad.absolute(y1) + self.eps
        a = self.theta_a * y1 / d
        return self.sign * self.theta_a * self.eps / (d * d * ad.sqrt(1.0 - a * a))

    def y1_dot(self, s1, y1, psi_f, kappa, s_dot, u, v):
        """``y1_dot = -kappa s_dot s1 + u sin psi_f + v cos psi_f`` [m/s]."""
        return -kappa * s_dot * s1 + u * ad.sin(psi_f) + v * ad.cos(psi_f)

    def yaw_rate(self, s1, y1, psi_f, kappa):
        """Desired yaw rate ``r_d`` [rad/s] and ``(s_dot, delta)``."""
        sd = self.target_speed(s1, psi_f)
        de = self.delta(y1)
        e = psi_f - de
        ydot_d = self.y1_dot(s1, y1, psi_f, kappa, sd, self.u_d, self.v_d)
        delta_dot = self.ddelta_dy1(y1) * ydot_d
        sigma = ad.cos(0.5 * (psi_f + de) + self.beta) * ad.sinc(0.5 * e)
        r_d = kappa * sd + delta_dot - self.K2 * e - self.gamma * y1 * self.V_d * sigma
        return r_d, sd, de

    # ---- Lyapunov pieces --------------------------------------------------------
    def V(self, s1, y1, psi_f):
        """``V = s1^2/2 + y1^2/2 + (psi_f - delta)^2 / (2 gamma)`` [m^2]."""
        e = psi_f - self.delta(y1)
        return 0.5 * s1**2 + 0.5 * y1**2 + 0.5 * e**2 / self.gamma

    def W(self, s1, y1, psi_f):
        """``V_dot`` at ``nu = phi``: ``-K1 s1^2 - K2/gamma e^2 + y1 V_d sin(delta + beta)``.

        With the corrected sign the last term is ``-theta_a V_d y1^2 / (|y1| + eps)``.
        """
        de = self.delta(y1)
        e = psi_f - de
        return (-self.K1 * s1**2 - self.K2 / self.gamma * e**2
                + y1 * self.V_d * np.sin(de + self.beta))

    def coupling(self, s1, y1, psi_f):
        """``L = dV/dx g2(x)`` (row of 3) [m, m, m^2/rad]; ``V_dot = W + L z``."""
        e = psi_f - self.delta(y1)
        gy = y1 - e * self.ddelta_dy1(y1) / self.gamma
        c, s = np.cos(psi_f), np.sin(psi_f)
        return np.stack([s1 * c + gy * s, -s1 * s + gy * c, e / self.gamma + 0.0 * s1],
                        axis=-1)

    def kinematics(self, s1, y1, psi_f, kappa, s_dot, nu):
        """``x_dot = g1(x) s_dot + g2(x) nu`` for ``x = (s1, y1, psi_f)``."""
        u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
        c, s = np.cos(psi_f), np.sin(psi_f)
        return (-s_dot * (1 - kappa * y1) + u * c - v * s,
                -kappa * s_dot * s1 + u * s + v * c,
                r - kappa * s_dot)

    def phi_and_rate(self, s1, y1, psi_f, kappa, dkappa_ds, nu):
        """``phi = [u_d, v_d, r_d]`` and its exact time derivative along ``nu``.

        The tangent of ``(s1, y1, psi_f, kappa)`` is the measured kinematics; a dual number
        carries it through ``r_d``. Returns ``(phi, phi_dot, s_dot, delta)``.
        """
        sd = self.target_speed(s1, psi_f)
        ds1, dy1, dpsi = self.kinematics(s1, y1, psi_f, kappa, sd, nu)
        r = self.yaw_rate(ad.Dual(s1, ds1), ad.Dual(y1, dy1), ad.Dual(psi_f, dpsi),
                          ad.Dual(kappa, dkappa_ds * sd))
        r_d, sdd, de = r
        zero = 0.0 * np.asarray(s1, float)
        phi = np.stack([zero + self.u_d, zero + self.v_d, r_d.val], axis=-1)
        phi_dot = np.stack([zero, zero, r_d.der], axis=-1)
        return phi, phi_dot, sdd.val, de.val


@dataclass(frozen=True)
class C1Constants:
    """Constants of condition C.1 on the region ``|y1| <= R_y``, ``|s1| <= R_s``.

    ``W <= -b1 |x~|^2`` with ``x~ = (s1, y1, psi_f - delta)``, ``|phi| <= b2 |x~| + b3``.
    """

    b1: float
    b2: float
    b3: float
    R_y: float
    R_s: float
    ddelta_max: float
    """``max |d delta / d y1|`` [rad/m]."""


def c1_constants(law: KinematicLaw, kappa_max: float, R_y: float, R_s: float) -> C1Constants:
    """Corrected C.1 constants (docs/theory.md sec. 3.4).

    ``b1 = min(K1, K2/gamma, theta_a V_d / (R_y + eps))`` (a minimum, not the paper's norm);
    ``b2 = sqrt((kappa K1)^2 + K2^2 + (gamma V_d)^2)``;
    ``b3 = sqrt(V_d^2 + (kappa V_d + dmax (V_d + kappa (K1 R_s + V_d) R_s))^2)``.
    """
    Vd = law.V_d
    b1 = min(law.K1, law.K2 / law.gamma, law.theta_a * Vd / (R_y + law.eps))
    y = np.linspace(0.0, R_y, 20001)
    dmax = float(np.max(np.abs(law.ddelta_dy1(y))))
    b2 = float(np.sqrt((kappa_max * law.K1) ** 2 + law.K2**2 + (law.gamma * Vd) ** 2))
    ddot_max = dmax * (Vd + kappa_max * (law.K1 * R_s + Vd) * R_s)
    b3 = float(np.sqrt(Vd**2 + (kappa_max * Vd + ddot_max) ** 2))
    return C1Constants(float(b1), b2, b3, float(R_y), float(R_s), dmax)
