"""Vessel models: ``M nu' + D(p) nu = B_u u``, thrusters, and the truth model.

Glossary: ``nu = [u, v, r]`` surge [m/s], sway [m/s], yaw rate [rad/s] (body frame);
``tau`` generalized force [N, N, N m]; ``p`` the surge speed used to schedule (the paper's
``v_x0``) [m/s]; ``q`` unmeasured uncertain scalars entering ``M`` and ``D`` affinely.

The built-in supply vessel is Fossen's MSS ``supply.m`` (bis system, L = 76.2 m,
m = 6000 t), converted to SI by ``M = m T Mbis T``, ``D = m sqrt(g/L) T Dbis T`` with
``T = diag(1, 1, L)`` (Fossen 1994, sec. 7.2; Fossen and Strand 1999). Valid for U < 3 m/s.
No I/O here.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .gnc import coriolis

if TYPE_CHECKING:  # annotations only: no pydantic on the simulate path
    from .spec import VesselSpec

G = 9.81
"""Gravity [m/s^2] (MSS uses 9.81)."""

SUPPLY_L = 76.2
SUPPLY_MASS = 6.0e6
SUPPLY_MBIS = np.array([[1.1274, 0.0, 0.0], [0.0, 1.8902, -0.0744], [0.0, -0.0744, 0.1278]])
SUPPLY_DBIS = np.array([[0.0358, 0.0, 0.0], [0.0, 0.1183, -0.0124], [0.0, -0.0041, 0.0308]])
SUPPLY_THRUSTER_T = np.array([
    [0.0, 0.0, 0.0, 0.0, 1.0, 1.0],
    [1.0, 1.0, 1.0, 1.0, 0.0, 0.0],
    [30.0, 22.0, -22.0, -30.0, -8.0, 8.0],
])
SUPPLY_THRUSTER_K = np.array([3.2, 3.2, 3.2, 3.2, 31.2, 31.2])
SUPPLY_N_MAX = np.array([250.0, 250.0, 250.0, 250.0, 160.0, 160.0])
SUPPLY_TIME_CONSTANT = 1.0
"""Propeller shaft-speed time constant of the supply vessel [s] (Fossen's
PythonVehicleSimulator ``supply.py``: ``T_n = 1``). pfctl lags the thrust with it."""
def coriolis_linearization(M: np.ndarray) -> np.ndarray:
    """``D1`` of the design model ``D(p) = D0 + p D1``: the full linearization of
    ``(C_RB(nu) + C_A(nu)) nu`` at ``nu = [p, 0, 0]``, divided by ``p`` [SI per m/s].

    With ``m``, ``x_g`` of ``M_RB`` and the added mass ``M_A = M - M_RB`` (entries
    ``a_ij``; Fossen 2011 eq. 6.51 writes them ``X_udot = -a11``, ...)::

        D1 = D1_RB + D1_A = [[0, 0, 0], [0, 0, m], [0, 0, m x_g]]
                          + [[0, 0, 0], [0, 0, a11], [0, a22 - a11, a23]]
           = [[0, 0, 0], [0, 0, M11], [0, M22 - M11, M23]]

    The sum depends on the total ``M`` only (``m + a11 = M11``, ``a22 - a11 = M22 - M11``,
    ``m x_g + a23 = M23``): no rigid-body split is needed. Linear maneuvering model
    ``N(u0) = D + u0 D1`` (Fossen 2011, sec. 7.1); derived in docs/theory.md sec. 2.1.
    The ``(a22 - a11) u0 v`` entry is the Munk moment.
    """
    D1 = np.zeros((3, 3))
    D1[1, 2] = M[0, 0]
    D1[2, 1] = M[1, 1] - M[0, 0]
    D1[2, 2] = M[1, 2]
    return D1


@dataclass(frozen=True)
class Thrusters:
    """``tau = T f``, ``f_i = K_i |n_i| n_i`` [N], ``|f_i| <= f_max_i``.

    ``K`` [N/rpm^2], ``n_max`` [rpm]; ``time_constant`` [s] of the shaft-speed lag
    ``n_dot = (n_cmd - n)/T`` (0: ideal, docs/theory.md sec. 2.3)."""

    T: np.ndarray
    K: np.ndarray
    n_max: np.ndarray
    time_constant: np.ndarray

    @property
    def f_max(self) -> np.ndarray:
        """Largest thrust of each thruster [N]."""
        return self.K * self.n_max**2

    @property
    def n(self) -> int:
        return self.T.shape[1]

    def shaft_speed(self, f: np.ndarray) -> np.ndarray:
        """Inverse of ``f = K |n| n`` [rpm]."""
        return np.sign(f) * np.sqrt(np.abs(f) / self.K)

    def thrust(self, n: np.ndarray) -> np.ndarray:
        """``f = K |n| n`` [N] at shaft speeds ``n`` [rpm] (..., n_thrusters)."""
        n = np.asarray(n, float)
        return self.K * np.abs(n) * n


@dataclass(frozen=True)
class Vessel:
    """Stateless description of the controller's model.

    ``D(p, q) = D0 + p D1 + sum_k q_k Dq[k]``, ``M(q) = M + sum_k (q_k - nominal_k) Mq[k]``;
    ``A = -M^-1 D``, ``B = M^-1 B_u``. ``M`` is the inertia at the nominal ``q`` (the one the
    controller uses); ``M_at``/``A_at``/``B_at`` give the matrices anywhere in the box.
    """

    M: np.ndarray
    D0: np.ndarray
    D1: np.ndarray
    B_u: np.ndarray
    tau_max: np.ndarray
    thrusters: Thrusters | None = None
    Dq: tuple[np.ndarray, ...] = ()
    q_range: tuple[tuple[float, float], ...] = ()
    q_nominal: tuple[float, ...] = ()
    q_names: tuple[str, ...] = ()
    Mq: tuple[np.ndarray, ...] = ()
    """Inertia coefficients per uncertain scalar (zero matrices where q is not in M)."""
    length: float = 1.0
    """Reference length for scaling [m]."""
    Minv: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "Minv", np.linalg.inv(self.M))

    def D(self, p, q=None) -> np.ndarray:
        """Damping matrix at surge speed ``p`` [m/s] (scalar or array -> (..., 3, 3))."""
        p = np.asarray(p, dtype=float)
        D = self.D0 + p[..., None, None] * self.D1
        q = self.q_nominal if q is None else q
        for qk, Dk in zip(q, self.Dq):
            D = D + np.asarray(qk, float)[..., None, None] * Dk
        return D

    def A(self, p, q=None) -> np.ndarray:
        """``A(p) = -M^-1 D(p)`` [1/s] (the paper prints ``M^-1 D``: sign slip)."""
        return -self.Minv @ self.D(p, q)

    @property
    def B(self) -> np.ndarray:
        """``B = M^-1 B_u``."""
        return self.Minv @ self.B_u

    def vertices(self, p_min: float, p_max: float) -> np.ndarray:
        """Corners of the parameter box: rows ``[p, q_1, ..., q_k]``; p varies slowest."""
        axes = [(p_min, p_max)] + list(self.q_range)
        return np.array(list(itertools.product(*axes)), dtype=float)

    @property
    def inertia_uncertain(self) -> bool:
        """True when some uncertain scalar enters ``M`` (the descriptor-form design)."""
        return any(np.any(Mk != 0) for Mk in self.Mq)

    def M_at(self, theta: np.ndarray) -> np.ndarray:
        """``M(q)`` at parameter rows ``theta = [p, q...]`` -> (n, 3, 3)."""
        theta = np.atleast_2d(np.asarray(theta, float))
        M = np.broadcast_to(self.M, (theta.shape[0], 3, 3)).copy()
        for k, Mk in enumerate(self.Mq):
            M += (theta[:, 1 + k] - self.q_nominal[k])[:, None, None] * Mk
        return M

    def D_at(self, theta: np.ndarray) -> np.ndarray:
        """``D(p, q)`` at parameter rows ``theta = [p, q...]`` -> (n, 3, 3)."""
        theta = np.atleast_2d(np.asarray(theta, float))
        qs = [theta[:, 1 + k] for k in range(len(self.Dq))]
        return self.D(theta[:, 0], qs if qs else None)

    def A_at(self, theta: np.ndarray) -> np.ndarray:
        """``A = -M(q)^-1 D(p, q)`` at parameter rows ``theta = [p, q...]`` -> (n, 3, 3)."""
        D = self.D_at(theta)
        if not self.inertia_uncertain:
            return -self.Minv @ D
        return -np.linalg.solve(self.M_at(theta), D)

    def B_at(self, theta: np.ndarray) -> np.ndarray:
        """``B = M(q)^-1 B_u`` at parameter rows ``theta`` -> (n, 3, 3)."""
        theta = np.atleast_2d(np.asarray(theta, float))
        if not self.inertia_uncertain:
            return np.broadcast_to(self.B, (theta.shape[0], 3, 3)).copy()
        return np.linalg.solve(self.M_at(theta), np.broadcast_to(self.B_u, (theta.shape[0], 3, 3)))


def supply_vessel(time_constant: float = SUPPLY_TIME_CONSTANT) -> Vessel:
    """Fossen's MSS supply vessel in SI with the full linear maneuvering model.

    ``D(p) = D0 + p D1``, ``D1 = D1_RB + D1_A`` the linearized rigid-body and added-mass
    Coriolis terms (:func:`coriolis_linearization`; they depend on the total ``M`` only).
    The paper's ``D(v_x0)`` has only ``D1_RB``
    (``D1[1, 2] = m``, ``D1[2, 2] = m x_G``); the added-mass part makes the vessel
    directionally unstable above about 1.86 m/s (docs/theory.md sec. 2.2).
    ``time_constant`` [s]: the thrusters' first-order lag (0: ideal thrusters).
    """
    L, m = SUPPLY_L, SUPPLY_MASS
    T = np.diag([1.0, 1.0, L])
    M = m * T @ SUPPLY_MBIS @ T
    D0 = m * np.sqrt(G / L) * T @ SUPPLY_DBIS @ T
    D1 = coriolis_linearization(M)
    thr = Thrusters(SUPPLY_THRUSTER_T.copy(), SUPPLY_THRUSTER_K.copy(), SUPPLY_N_MAX.copy(),
                    np.full(6, float(time_constant)))
    return Vessel(M=M, D0=D0, D1=D1, B_u=np.eye(3), tau_max=capacity(thr), thrusters=thr,
                  length=L)


def capacity(thr: Thrusters) -> np.ndarray:
    """Largest generalized force in each DOF alone [N, N, N m]: ``sum_j |T_ij| f_max_j``."""
    return np.abs(thr.T) @ thr.f_max


def from_spec(spec: VesselSpec) -> Vessel:
    """Build the vessel a spec describes (unchecked: :func:`pfctl.build.build` checks that
    ``M(q)`` stays positive definite on the uncertainty box)."""
    if spec.model == "supply":
        tc = (SUPPLY_TIME_CONSTANT if spec.thruster_time_constant is None
              else spec.thruster_time_constant)
        base = supply_vessel(tc)
        M, D0, D1, thr, L = base.M, base.D0, base.D1, base.thrusters, base.length
    else:
        M, D0, D1 = (np.array(getattr(spec, k), float) for k in ("M", "D0", "D1"))
        M = 0.5 * (M + M.T)
        thr = None
        L = float(np.sqrt(M[2, 2] / M[1, 1]))
    if spec.thrusters is not None:
        t = spec.thrusters
        thr = Thrusters(np.array(t.T, float), np.array(t.K, float),
                        np.array(t.n_max_rpm, float),
                        np.array(t.time_constant or [0.0] * len(t.K), float))
    B_u = np.eye(3) if spec.B_u is None else np.array(spec.B_u, float)
    if spec.tau_max is not None:
        tau_max = np.array(spec.tau_max, float)
    else:
        assert thr is not None  # VesselSpec refuses a custom vessel with neither
        tau_max = capacity(thr)
    unc = spec.uncertainty
    zero = np.zeros((3, 3))
    Mq = tuple(zero if u.M_coef is None else 0.5 * (np.array(u.M_coef, float)
                                                     + np.array(u.M_coef, float).T)
               for u in unc)
    nominal = tuple(u.nominal if u.nominal is not None else 0.5 * (u.min + u.max)
                    for u in unc)
    M_nom = M + sum((qk * Mk for qk, Mk in zip(nominal, Mq)), zero)
    return Vessel(
        M=M_nom, D0=D0, D1=D1, B_u=B_u, tau_max=tau_max, thrusters=thr,
        Dq=tuple(zero if u.D_coef is None else np.array(u.D_coef, float) for u in unc),
        q_range=tuple((u.min, u.max) for u in unc),
        q_nominal=nominal,
        q_names=tuple(u.name for u in unc),
        Mq=Mq,
        length=L,
    )


# --------------------------------------------------------------------------- truth plant
@dataclass(frozen=True)
class TruthPlant:
    """3-DOF ``M nu_r' + C(nu_r) nu_r + D nu_r = tau`` (Fossen 2011, eq. 6.111 with a
    constant irrotational current, ``nu_r = nu - nu_c``), ``C = C_RB + C_A``.

    ``M`` and ``D0`` are the controller's with scale factors the controller does not know.
    The ``m u r`` term of the paper's ``D(v_x0)`` is part of ``C_RB`` here, so ``D`` is
    ``D0`` only. ``C_RB`` and ``C_A`` have the same 3-DOF structure and are linear in their
    inertia, so ``C`` depends on the total ``M`` only (:func:`pfctl.gnc.coriolis`): no
    rigid-body/added-mass split is needed (docs/theory.md sec. 2.4).
    """

    M: np.ndarray
    D: np.ndarray
    current: np.ndarray
    """Current velocity in NED [m/s] (north, east)."""
    Minv: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "Minv", np.linalg.inv(self.M))

    def coriolis(self, nu: np.ndarray) -> np.ndarray:
        """``(C_RB(nu) + C_A(nu)) nu`` for 3-DOF [N, N, N m] (:func:`pfctl.gnc.coriolis`)."""
        return coriolis(self.M, nu)


def truth_plant(vessel: Vessel, M_scale, D_scale, current_ned, q=None) -> TruthPlant:
    """The truth plant built from the controller's model and scale errors.

    ``M_truth = S M(q) S`` with ``S = diag(sqrt(M_scale))`` (diagonal entries scaled by
    ``M_scale``, symmetry kept); ``D_truth = diag(D_scale) D0(q)``, ``D0(q) = D(0, q)``;
    ``q`` the uncertain scalars' values (default: nominal, ``M(q) = M``).
    """
    S = np.diag(np.sqrt(np.asarray(M_scale, float)))
    if q is None:
        M_q, D0_q = vessel.M, vessel.D(0.0)
    else:
        theta = np.array([[0.0, *q]], float)
        M_q, D0_q = vessel.M_at(theta)[0], vessel.D_at(theta)[0]
    M = S @ M_q @ S
    D = np.diag(np.asarray(D_scale, float)) @ D0_q
    return TruthPlant(M=M, D=D, current=np.asarray(current_ned, float))
