"""Comparison baseline: integral line-of-sight guidance with a velocity/heading PID.

Guidance (Fossen 2011, sec. 10.3.3; MSS ``ILOSpsi``; Borhaug, Pavlov and Pettersen 2008),
in this package's convention (``y1 > 0``: vessel to starboard of the path; headings NED,
clockwise positive; ``kappa_p`` the path curvature of :mod:`pfctl.paths`):

    psi_d    = psi_c - atan((y1 + kappa y_int) / Delta)
    y_int'   = Delta y1 / (Delta^2 + (y1 + kappa y_int)^2)

where ``psi_c`` is the path tangent at the projection point ``s`` of the vessel. Unlike the
Kaminer law there is no virtual target with its own dynamics: ``s`` follows the orthogonal
projection of the vessel on the path, ``s' = (c vx + s vy + k_s s1) / (1 - kappa_p y1)``
(``vx, vy`` the ground velocity, ``(c, s)`` the tangent; the ``k_s s1`` term only removes
numerical drift, so ``s1 = 0`` throughout).

Tuning rule (docs/theory.md sec. 7, "ILOS + PID baseline"), applied from the vessel's
model by :func:`ilos_parameters` and :func:`pole_placement` unless the spec gives numbers:

- lookahead ``Delta = n L`` with ``n`` = ``lookahead_lengths`` in 1..2 ship lengths
  (Fossen 2011, sec. 10.3.2); default 1 (supply vessel: 76.2 m);
- ILOS gain ``sigma`` (``kappa``), a speed [m/s]: on the straight line, linearized about
  the path with the heading loop taken as fast, ``y1'' + (U/Delta) y1' + (U sigma/Delta^2)
  y1 = 0``, i.e. ``w_los = sqrt(U sigma)/Delta``, ``zeta_los = sqrt(U/sigma)/2``; hence
  ``sigma = U / (4 zeta_los^2)``, default ``zeta_los = 1/sqrt(2)``: ``sigma = U/2`` (1 m/s at
  2 m/s). Borhaug et al. (2008) and Caharija et al. (2016) prove uniform global asymptotic
  convergence of ``y1`` to zero under a constant current of speed ``V < V_max`` for
  ``0 < sigma < U - V_max`` (plus a lower bound on ``Delta`` for underactuated vessels,
  which this fully actuated one, sway regulated to zero, does not need); ``sigma = U/2``
  covers currents up to ``U/2`` (1 m/s);
- the velocity and heading loops by pole placement (Fossen 2011, ch. 12; 2021 ed.,
  sec. 15.3, MSS ``PIDpolePlacement``) on the decoupled nominal model of each degree of
  freedom, ``m_i nu_i' + d_i nu_i = tau_i`` with ``m_i = M_ii``, ``d_i = D(u_d)_ii``, plus
  the model feed-forward ``tau_ff = D(u) nu_ref``, ``nu_ref = (u_d, 0, r_ff)``,
  ``r_ff = kappa_p u_d``:

  - surge PI to ``u_d``: both closed-loop poles at ``-w_u``:
    ``Kp_u = 2 m_u w_u - d_u``, ``Ki_u = m_u w_u^2``;
  - sway P to ``v = 0``: pole at ``-w_v``: ``Kp_v = max(m_v w_v - d_v, 0)``;
  - heading PID from its bandwidth ``w_b`` and damping ``zeta``: natural frequency
    ``w_n = w_b / sqrt(1 - 2 zeta^2 + sqrt(4 zeta^4 - 4 zeta^2 + 2))``, ``Kp = m_r w_n^2``,
    ``Kd = 2 zeta w_n m_r - d_r``, ``Ki = Kp w_n / 10``, on ``e = ssa(psi - psi_d)`` and
    ``r - r_ff``; default ``w_b = 0.064`` rad/s, ``zeta = 1``: ``w_n = 0.0994`` rad/s, 5x the
    ILOS loop's ``w_los = 0.0186`` rad/s (cascade separation) and 10x below the 1 s
    thruster lag.

No anti-windup (the integrators are slow); the same thrust allocation as the Kaminer
controller is applied by the closed loop. The baseline has no Lyapunov certificate.

Controller states ``xi = [y_int, int(u - u_d) dt, int(e) dt]`` [s, m, rad s]. Every
function is vectorized over leading axes. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .guidance import path_errors, ssa
from .vessel import Vessel

if TYPE_CHECKING:  # annotations only: no pydantic on the simulate path
    from .spec import BaselineSpec

N_STATES = 3
"""Number of controller states ``xi``."""

PROJECTION_GAIN = 0.2
"""``k_s`` [1/s]: removes numerical drift of the projection point (``s1 -> 0``)."""

MIN_METRIC = 0.05
"""Lower bound on ``1 - kappa_p y1`` (the projection is singular at the centre of
curvature) [-]."""


@dataclass(frozen=True)
class BaselineGains:
    """PID gains in SI: surge [N s/m, N/m], sway [N s/m], heading [N m/rad, N m s/rad,
    N m/(rad s)]."""

    Kp_u: float
    Ki_u: float
    Kp_v: float
    Kp_psi: float
    Kd_psi: float
    Ki_psi: float


def natural_frequency(w_b, zeta):
    """Natural frequency [rad/s] of a second-order loop of bandwidth ``w_b`` [rad/s] and
    relative damping ``zeta`` [-] (Fossen 2011, ch. 12)."""
    z2 = zeta * zeta
    return w_b / np.sqrt(1.0 - 2.0 * z2 + np.sqrt(4.0 * z2 * z2 - 4.0 * z2 + 2.0))


def ilos_parameters(vessel: Vessel, b: BaselineSpec, u_d: float) -> tuple[float, float]:
    """``(Delta, sigma)`` [m, m/s]: the spec's values, else ``Delta = lookahead_lengths L``
    and ``sigma = u_d / (4 los_damping^2)`` (see the module docstring)."""
    Dl = b.lookahead if b.lookahead is not None else b.lookahead_lengths * vessel.length
    sigma = b.kappa if b.kappa is not None else u_d / (4.0 * b.los_damping**2)
    return float(Dl), float(sigma)


def pole_placement(vessel: Vessel, b: BaselineSpec, u_d: float) -> BaselineGains:
    """Gains from the nominal model's diagonal at ``u = u_d`` (see the module docstring)."""
    M = vessel.M
    D = vessel.D(u_d)
    m_u, m_v, m_r = M[0, 0], M[1, 1], M[2, 2]
    d_u, d_v, d_r = D[0, 0], D[1, 1], D[2, 2]
    w_u, w_v, z = b.surge_bandwidth, b.sway_bandwidth, b.zeta
    w_n = natural_frequency(b.heading_bandwidth, z)
    Kp_psi = m_r * w_n**2
    return BaselineGains(
        Kp_u=float(max(2.0 * m_u * w_u - d_u, 0.0)), Ki_u=float(m_u * w_u**2),
        Kp_v=float(max(m_v * w_v - d_v, 0.0)),
        Kp_psi=float(Kp_psi), Kd_psi=float(max(2.0 * z * w_n * m_r - d_r, 0.0)),
        Ki_psi=float(Kp_psi * w_n / 10.0))


@dataclass(frozen=True)
class BaselineController:
    """ILOS guidance with PID velocity/heading control (stateless; ``xi`` travels beside)."""

    lookahead: float
    """Delta [m]."""
    kappa: float
    """ILOS integral gain sigma [m/s]."""
    u_d: float
    """Desired surge speed [m/s]."""
    vessel: Vessel
    gains: BaselineGains

    n_states = N_STATES

    @classmethod
    def from_spec(cls, b: BaselineSpec, u_d: float, vessel: Vessel) -> BaselineController:
        Dl, sigma = ilos_parameters(vessel, b, u_d)
        return cls(Dl, sigma, float(u_d), vessel, pole_placement(vessel, b, u_d))

    def los(self, y1, y_int):
        """``(delta, y_int_dot)``: the LOS angle ``psi_d - psi_c`` [rad] and the ILOS rate
        [-] (``y_int`` is a time [s], ``kappa y_int`` a distance [m])."""
        Dl = self.lookahead
        ye = y1 + self.kappa * y_int
        return -np.arctan(ye / Dl), Dl * y1 / (Dl * Dl + ye * ye)

    def command(self, eta, nu, s, xi, path, v_ground) -> dict:
        """Commanded ``tau`` and the signals and state rates of the baseline.

        ``eta``, ``nu`` (..., 3); ``s`` (...); ``xi`` (..., 3); ``v_ground`` (..., 2) the
        ground velocity in NED [m/s]. Returns ``tau_cmd``, ``u`` (= ``tau_cmd``),
        ``xi_dot``, ``s_dot``, ``psi_d``, ``delta``, ``phi`` (= ``nu_ref``), ``phi_dot``,
        ``z`` (= ``nu - nu_ref``), ``s1``, ``y1``, ``psi_f``, ``psi_c``, ``kappa``.
        """
        eta = np.asarray(eta, float)
        nu = np.asarray(nu, float)
        xi = np.asarray(xi, float)
        s1, y1, psi_f, psi_c, kappa = path_errors(eta, s, path)
        delta, yint_dot = self.los(y1, xi[..., 0])
        psi_d = psi_c + delta
        e = ssa(eta[..., 2] - psi_d)
        r_ff = kappa * self.u_d
        zero = 0.0 * y1
        nu_ref = np.stack([zero + self.u_d, zero, r_ff], axis=-1)
        z = nu - nu_ref
        g = self.gains
        D = self.vessel.D(nu[..., 0])
        tau_ff = np.einsum("...ij,...j->...i", D, nu_ref)
        tau_fb = np.stack([-g.Kp_u * z[..., 0] - g.Ki_u * xi[..., 1],
                           -g.Kp_v * nu[..., 1],
                           -g.Kp_psi * e - g.Kd_psi * z[..., 2] - g.Ki_psi * xi[..., 2]],
                          axis=-1)
        tau = tau_ff + tau_fb
        c, sn = np.cos(psi_c), np.sin(psi_c)
        metric = np.maximum(1.0 - kappa * y1, MIN_METRIC)
        s_dot = (c * v_ground[..., 0] + sn * v_ground[..., 1] + PROJECTION_GAIN * s1) / metric
        xi_dot = np.stack([yint_dot, z[..., 0], e], axis=-1)
        return dict(u=tau, tau_cmd=tau, xi_dot=xi_dot, s_dot=s_dot, psi_d=psi_d,
                    delta=delta, phi=nu_ref, phi_dot=0.0 * nu_ref, z=z, s1=s1, y1=y1,
                    psi_f=psi_f, psi_c=psi_c, kappa=kappa)
