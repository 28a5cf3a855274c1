"""Current-compensating path following: a current observer and the crab-angle law
(docs/theory.md sec. 9).

Kinematics ``eta_dot = R(psi) nu + V_c``, ``nu`` relative to the water, ``V_c`` a constant
(or slowly varying) current in NED. The controller carries four states beside the target's
arc length ``s``: the observer's position ``q_hat`` and current ``V_hat`` [m, m/s]:

    q_hat_dot = R(psi) [u, v] + V_hat + k1 (q - q_hat),    V_hat_dot = k2 (q - q_hat)

(``q`` the measured position). Its error ``xi = (q - q_hat, V_c - V_hat)`` obeys a linear,
time-invariant, exponentially stable system of its own, on any path. The law uses the
smoothly saturated estimate ``Vu = S(V_hat)`` (``|Vu| < r1``, ``S`` = identity inside
``r0 = current_max``, 1-Lipschitz, never farther from ``V_c`` than ``V_hat`` when
``|V_c| <= r0``). Glossary (the rest as in :mod:`pfctl.guidance`):

- ``(c_s, c_y) = R(psi_c)^T Vu`` [m/s], ``rho = c_y / V_d`` [-]
- ``s_dot = K1 s1 + u_d cos psi_f - v_d sin psi_f + c_s`` (virtual target)
- ``a = (rho + sg)/(1 + rho sg)``, ``sg = theta_a y1/(|y1| + eps)``,
  ``delta = -beta - asin(a)``: on the path ``sin(delta + beta) = -rho`` (crab angle)
- ``r_d = kappa s_dot + delta_y y1_dot_d - delta_rho kappa s_dot c_s / V_d - K2 e
  - gamma y1 V_d sigma`` (``y1_dot_d`` with ``Vu`` for the current)

With ``V1 = V + mu z^T P z`` (same form as without current) the exact identity is
``V1_dot = W - z^T Q z + (tau1 + tau2) . (V_c - Vu) + eps_q``, ``W <= 0``, and
``V_T = V1 + beta xi^T (I x P_o) xi`` decreases strictly on the C.1 region for
``beta > beta_min`` (docs/theory.md sec. 9.5).

Every function is vectorized over leading axes; the law's pieces accept
:class:`pfctl.ad.Dual` numbers (``phi_dot`` and ``grad r_d`` are exact). No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import ad
from . import bias as bias_mod
from .control import Controller
from .guidance import KinematicLaw, path_errors

STATE_NAMES = ("s", "q_hat_x", "q_hat_y", "Vc_hat_x", "Vc_hat_y", *bias_mod.STATE_NAMES)
"""Controller-state layout ``[s, q_hat, V_hat, nu_hat, b_hat]`` [m, m, m, m/s, m/s, m/s,
m/s, rad/s, m/s^2, m/s^2, rad/s^2] (the bias observer's states: :mod:`pfctl.bias`)."""


def _tanh(x):
    if isinstance(x, ad.Dual):
        t = np.tanh(x.val)
        return ad.Dual(t, (1.0 - t * t) * x.der)
    return np.tanh(x)


@dataclass(frozen=True)
class Saturation:
    """Smooth radial saturation ``S(V) = sigma(|V|) V/|V|`` of the current estimate.

    ``sigma(r) = r`` for ``r <= r0``, ``r0 + (r1 - r0) tanh((r - r0)/(r1 - r0))`` beyond:
    C^2, ``0 < sigma' <= 1``, ``sigma(r) < r1``. Hence ``S`` is 1-Lipschitz (the
    Jacobian's singular values are ``sigma'`` and ``sigma/r``) and, for ``|V_c| <= r0``,
    ``|V_c - S(V)| <= |V_c - V|`` (docs/theory.md sec. 9.4).
    """

    r0: float
    """Largest current covered, ``design.current_max`` [m/s]."""
    r1: float
    """Bound of the saturated estimate [m/s]."""

    def __post_init__(self):
        if not 0.0 < self.r0 < self.r1:
            raise ValueError("saturation needs 0 < r0 < r1")

    def apply(self, Vx, Vy):
        """``S(V)`` as ``(x, y)`` [m/s] (Dual-friendly)."""
        q = Vx * Vx + Vy * Vy
        out = ad.value(q) > self.r0**2
        if isinstance(q, ad.Dual):
            q = ad.Dual(np.where(out, q.val, self.r0**2), np.where(out, q.der, 0.0))
        else:
            q = np.where(out, q, self.r0**2)
        r = ad.sqrt(q)
        w = self.r1 - self.r0
        f = (self.r0 + w * _tanh((r - self.r0) / w)) / r  # 1 (and f' = 0) inside r0
        return f * Vx, f * Vy


@dataclass(frozen=True)
class Observer:
    """Current observer ``q_hat' = R(psi)[u, v] + V_hat + k1 q~``, ``V_hat' = k2 q~``.

    Error ``xi_i = (q~_i, V~_i)`` per NED axis: ``xi' = A_o xi + [0, V_c']``,
    ``A_o = [[-k1, 1], [-k2, 0]]``; ``k1 = 2 zeta w``, ``k2 = w^2`` put both poles at
    ``-w`` for ``zeta = 1``.
    """

    k1: float
    """[1/s]."""
    k2: float
    """[1/s^2]."""

    @classmethod
    def from_bandwidth(cls, w: float, zeta: float = 1.0) -> Observer:
        return cls(2.0 * zeta * w, w * w)

    @property
    def A(self) -> np.ndarray:
        return np.array([[-self.k1, 1.0], [-self.k2, 0.0]])

    @property
    def P(self) -> np.ndarray:
        """``P_o`` with ``P_o A_o + A_o^T P_o = -I`` (closed form of the 2 x 2 Lyapunov
        equation)."""
        from scipy.linalg import solve_continuous_lyapunov

        return solve_continuous_lyapunov(self.A.T, -np.eye(2))

    def rates(self, q, psi, nu, q_hat, V_hat):
        """``(q_hat_dot, V_hat_dot)`` (..., 2) each [m/s, m/s^2]."""
        c, s = np.cos(psi), np.sin(psi)
        qt = q - q_hat
        vel = np.stack([c * nu[..., 0] - s * nu[..., 1], s * nu[..., 0] + c * nu[..., 1]], -1)
        return vel + V_hat + self.k1 * qt, self.k2 * qt


@dataclass(frozen=True)
class CurrentLaw:
    """The crab-angle kinematic law with the saturated estimate; ``kin`` holds the gains."""

    kin: KinematicLaw
    sat: Saturation
    observer: Observer
    beta: float = float("nan")
    """Weight of the observer term in the recorded ``V_T = V1 + beta W_o`` [m^2 s]
    (:func:`from_spec`: ``2 beta_min``); NaN: not computed."""
    bias: bias_mod.BiasObserver | None = None
    """The force-bias observer (integral action, docs/theory.md sec. 9.11); None: none
    (its states, if carried, are frozen and ``b_hat = 0``)."""
    beta_b: float = 0.0
    """Weight of the bias observer's term ``beta_b W_b`` in ``V_T`` [m^2 s^3]
    (:func:`from_spec`: ``2 beta_b_min``)."""

    def frame(self, psi_c, Vx, Vy):
        """``(c_s, c_y) = R(psi_c)^T V`` [m/s]."""
        cc, sc = ad.cos(psi_c), ad.sin(psi_c)
        return cc * Vx + sc * Vy, -sc * Vx + cc * Vy

    def approach(self, y1, rho):
        """``(delta, delta_y, delta_rho, a)``: the crab-compensated approach angle [rad],
        its partial derivatives [rad/m], [rad] and ``a = -sin(delta + beta)`` [-]."""
        kin = self.kin
        d = ad.absolute(y1) + kin.eps
        sg = kin.theta_a * y1 / d
        den = 1.0 + rho * sg
        a = (rho + sg) / den
        root = ad.sqrt(1.0 - a * a)
        return (-kin.beta - ad.arcsin(a),
                -(1.0 - rho * rho) / (den * den) * kin.theta_a * kin.eps / (d * d * root),
                -(1.0 - sg * sg) / (den * den * root), a)

    def parts(self, s1, y1, psi_f, kappa, psi_c, Vx, Vy) -> dict:
        """The law's pieces at one state, ``(Vx, Vy)`` the saturated estimate (Dual-friendly).
        """
        kin = self.kin
        c_s, c_y = self.frame(psi_c, Vx, Vy)
        rho = c_y / kin.V_d
        sd = kin.target_speed(s1, psi_f) + c_s
        de, d_y, d_rho, a = self.approach(y1, rho)
        e = psi_f - de
        ydot_d = kin.y1_dot(s1, y1, psi_f, kappa, sd, kin.u_d, kin.v_d) + c_y
        # delta_dot along the model: the path frame turns (rho' = -kappa s_dot c_s / V_d);
        # the estimate's own rate is left out (a cross term in xi, docs/theory.md sec. 9.3).
        delta_dot = d_y * ydot_d - d_rho * kappa * sd * c_s / kin.V_d
        sigma = ad.cos(0.5 * (psi_f + de) + kin.beta) * ad.sinc(0.5 * e)
        r_d = kappa * sd + delta_dot - kin.K2 * e - kin.gamma * y1 * kin.V_d * sigma
        return dict(r_d=r_d, s_dot=sd, delta=de, delta_y=d_y, delta_rho=d_rho, a=a, e=e,
                    g_y=y1 - e * d_y / kin.gamma, rho=rho, c_s=c_s, c_y=c_y)

    def V(self, s1, y1, psi_f, psi_c, Vx, Vy):
        """``V = s1^2/2 + y1^2/2 + (psi_f - delta)^2/(2 gamma)`` [m^2] with this ``delta``."""
        rho = self.frame(psi_c, Vx, Vy)[1] / self.kin.V_d
        e = psi_f - self.approach(y1, rho)[0]
        return 0.5 * s1**2 + 0.5 * y1**2 + 0.5 * e**2 / self.kin.gamma

    def W(self, s1, y1, psi_f, psi_c, Vx, Vy):
        """``-K1 s1^2 - (K2/gamma) e^2 - V_d y1 (a - rho)`` [m^2/s] (``V_dot`` at
        ``nu = phi``, ``V_c = Vu``, ``V_hat' = 0``); ``y1 (a - rho) >= theta_a (1 - |rho|)
        y1^2/(|y1| + eps)``."""
        kin = self.kin
        rho = self.frame(psi_c, Vx, Vy)[1] / kin.V_d
        de, _, _, a = self.approach(y1, rho)
        e = psi_f - de
        return -kin.K1 * s1**2 - kin.K2 / kin.gamma * e**2 - kin.V_d * y1 * (a - rho)

    @staticmethod
    def coupling(s1, g_y, e, psi_f, gamma):
        """``L = dV/dx g2 = [s1 cos + g_y sin, -s1 sin + g_y cos, e/gamma]`` (row of 3)."""
        c, s = np.cos(psi_f), np.sin(psi_f)
        return np.stack([s1 * c + g_y * s, -s1 * s + g_y * c, e / gamma + 0.0 * s1], axis=-1)

    def grad_rd(self, s1, y1, psi_f, kappa, psi_c, Vx, Vy):
        """``(dr_d/ds1, dr_d/dy1)`` [rad/(s m)], exact (two dual passes)."""
        one, zero = 1.0 + 0.0 * s1, 0.0 * s1
        g1 = self.parts(ad.Dual(s1, one), ad.Dual(y1, zero), psi_f, kappa, psi_c, Vx, Vy)
        g2 = self.parts(ad.Dual(s1, zero), ad.Dual(y1, one), psi_f, kappa, psi_c, Vx, Vy)
        return g1["r_d"].der, g2["r_d"].der


def command(ctrl: Controller, law: CurrentLaw, eta, nu, s, q_hat, V_hat, path,
            grad: bool = True, k0=None, nu_hat=None, b_hat=None) -> dict:
    """Commanded input and every signal of the current-compensating feedforward law.

    ``eta``, ``nu`` (..., 3); ``s`` (...); ``q_hat``, ``V_hat`` (..., 2).
    ``u = K z + B^-1 (phi_dot - A(p) phi - P^-1 (Kz z + L^T)/(2 mu))`` (control.py's law,
    with ``phi``, ``phi_dot`` and ``L`` of the crab-angle law). Returns a dict with ``u``,
    ``tau_cmd``, ``phi``, ``phi_dot``, ``z``, ``L``, ``s_dot``, ``state_dot`` (..., 5) =
    ``[s_dot, q_hat_dot, V_hat_dot]``, ``Vu`` and ``Vu_dot`` (..., 2), ``delta``, ``e``,
    ``g_y``, ``delta_rho``, ``grad`` (..., 2) = ``R(psi_c) grad r_d``, ``s1``, ``y1``,
    ``psi_f``, ``psi_c``, ``kappa``, ``dkappa``, ``K``. ``grad=False`` skips ``grad`` (two
    dual passes), which only :func:`V1_rate` needs: the right-hand side does not. ``k0``:
    the run's heading branch (:func:`pfctl.guidance.path_errors`; None: wrapped).

    Bias observer (sec. 9.11): ``nu_hat``, ``b_hat`` (..., 3) its states (None: ``nu``
    and 0); the law subtracts ``f_u = S(M b_hat)`` from ``tau_cmd`` when ``law.bias`` is
    set and enabled. With ``law.bias`` set or ``nu_hat`` given, ``state_dot`` is (..., 11)
    = ``[s_dot, q_hat_dot, V_hat_dot, nu_hat_dot, b_hat_dot]`` (else (..., 5)); ``f_u``
    (..., 3) is returned too.
    """
    eta = np.asarray(eta, float)
    nu = np.asarray(nu, float)
    q_hat = np.asarray(q_hat, float)
    V_hat = np.asarray(V_hat, float)
    kin = law.kin
    s1, y1, psi_f, psi_c, kappa = path_errors(eta, s, path, k0)
    dk = path.dcurvature(s)
    qh_dot, Vh_dot = law.observer.rates(eta[..., :2], eta[..., 2], nu, q_hat, V_hat)
    Su = law.sat.apply(ad.Dual(V_hat[..., 0], Vh_dot[..., 0]),
                       ad.Dual(V_hat[..., 1], Vh_dot[..., 1]))
    Vx, Vy = Su[0].val, Su[1].val
    base = law.parts(s1, y1, psi_f, kappa, psi_c, Vx, Vy)
    sd, e = base["s_dot"], base["e"]
    zero = 0.0 * s1
    phi = np.stack([zero + kin.u_d, zero + kin.v_d, base["r_d"]], axis=-1)
    z = nu - phi
    L = law.coupling(s1, base["g_y"], e, psi_f, kin.gamma)
    # phi_dot along the estimated motion: measured nu, the estimate Vu for the current.
    u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
    cf, sf = np.cos(psi_f), np.sin(psi_f)
    ds1 = -sd * (1 - kappa * y1) + u * cf - v * sf + base["c_s"]
    dy1 = -kappa * sd * s1 + u * sf + v * cf + base["c_y"]
    rd = law.parts(ad.Dual(s1, ds1), ad.Dual(y1, dy1), ad.Dual(psi_f, r - kappa * sd),
                   ad.Dual(kappa, dk * sd), ad.Dual(psi_c, kappa * sd),
                   ad.Dual(Vx, Su[0].der), ad.Dual(Vy, Su[1].der))["r_d"]
    phi_dot = np.stack([zero, zero, rd.der], axis=-1)
    K = ctrl.gain(u)
    A = ctrl.vessel.A(ctrl.scheduling(u))
    corr = (z @ ctrl.PinvKz.T + L @ ctrl.Pinv.T) / (2.0 * ctrl.mu)
    ff = phi_dot - np.einsum("...ij,...j->...i", A, phi) - corr
    uu = np.einsum("...ij,...j->...i", K, z) + np.einsum("ij,...j->...i", ctrl.Binv, ff)
    carried = nu_hat is not None  # the caller carries the bias observer's states
    nu_hat = nu if nu_hat is None else np.asarray(nu_hat, float)
    b_hat = 0.0 * nu if b_hat is None else np.asarray(b_hat, float)
    bo = law.bias
    if bo is not None and bo.enabled:  # integral action: tau_cmd = B_u u - S(M b_hat)
        f_u = bo.saturate(np.einsum("ij,...j->...i", ctrl.vessel.M, b_hat))
        uu = uu - np.einsum("ij,...j->...i", ctrl.Binv @ ctrl.vessel.Minv, f_u)
    else:
        f_u = 0.0 * b_hat
    tau = np.einsum("ij,...j->...i", ctrl.vessel.B_u, uu)
    rates = [sd[..., None], qh_dot, Vh_dot]
    if bo is not None:
        rates += list(bo.rates(ctrl.vessel, nu, nu_hat, b_hat, tau))
    elif carried:  # states carried without an observer: frozen
        rates += [0.0 * nu, 0.0 * nu]
    if grad:
        g1, g2 = law.grad_rd(s1, y1, psi_f, kappa, psi_c, Vx, Vy)
    else:
        g1 = g2 = np.full(np.shape(s1), np.nan)
    cc, sc = np.cos(psi_c), np.sin(psi_c)
    return dict(u=uu, tau_cmd=tau, phi=phi, phi_dot=phi_dot, z=z, L=L, s_dot=sd,
                state_dot=np.concatenate(rates, axis=-1), f_u=f_u,
                Vu=np.stack([Vx, Vy], -1), Vu_dot=np.stack([Su[0].der, Su[1].der], -1),
                delta=base["delta"], e=e, g_y=base["g_y"], delta_rho=base["delta_rho"],
                grad=np.stack([cc * g1 - sc * g2, sc * g1 + cc * g2], -1),
                s1=s1, y1=y1, psi_f=psi_f, psi_c=psi_c, kappa=kappa, dkappa=dk, K=K)


def V1(ctrl: Controller, law: CurrentLaw, sig: dict):
    """``V1 = V + mu z^T P z`` [m^2] at the signals of :func:`command`."""
    V = law.V(sig["s1"], sig["y1"], sig["psi_f"], sig["psi_c"], sig["Vu"][..., 0],
              sig["Vu"][..., 1])
    return V + ctrl.mu * np.einsum("...i,ij,...j->...", sig["z"], ctrl.P, sig["z"])


def V1_rate(ctrl: Controller, law: CurrentLaw, sig: dict, V_c, f=0.0):
    """``V1_dot`` by the identity of docs/theory.md sec. 9.3, for the true current ``V_c``:
    ``W - z^T Q z + (tau1 + tau2) . (V_c - Vu) + eps_q + 2 mu z^T P M^-1 (f - f_u)``
    [m^2/s]. Nominal model plus a bias force ``f`` [N, N, N m] (sec. 9.11; ``f_u`` the
    saturated estimate the law subtracts), ``u`` in the design range, no saturation.

    ``tau1 = R(psi_c) [s1, g_y]``, ``tau2 = -2 mu (P z)_3 R(psi_c) grad r_d``,
    ``eps_q = -(e delta_rho / (gamma V_d)) (R(psi_c)^T Vu_dot)_y``.
    """
    kin = law.kin
    z = sig["z"]
    u = z[..., 0] + kin.u_d
    F = ctrl.vessel.A(ctrl.scheduling(u)) + np.einsum("ij,...jk->...ik", ctrl.vessel.B,
                                                      ctrl.gain(u))
    PF = np.einsum("ij,...jk->...ik", ctrl.P, F)
    Q = ctrl.Kz - ctrl.mu * (PF + np.swapaxes(PF, -1, -2))
    Vu = sig["Vu"]
    W = law.W(sig["s1"], sig["y1"], sig["psi_f"], sig["psi_c"], Vu[..., 0], Vu[..., 1])
    pc, cc, sc = sig["psi_c"], np.cos(sig["psi_c"]), np.sin(sig["psi_c"])
    t1 = np.stack([cc * sig["s1"] - sc * sig["g_y"], sc * sig["s1"] + cc * sig["g_y"]], -1)
    t2 = -2.0 * ctrl.mu * (z @ ctrl.P[2])[..., None] * sig["grad"]
    Vt = np.asarray(V_c, float) - Vu
    Vd = sig["Vu_dot"]
    eps_q = (-sig["e"] * sig["delta_rho"] / (kin.gamma * kin.V_d)
             * (-np.sin(pc) * Vd[..., 0] + np.cos(pc) * Vd[..., 1]))
    fb = np.einsum("ij,...j->...i", ctrl.vessel.Minv, f - sig.get("f_u", 0.0 * z))
    bias_term = 2.0 * ctrl.mu * np.einsum("...i,ij,...j->...", z, ctrl.P, fb)
    return (W - np.einsum("...i,...ij,...j->...", z, Q, z) + np.sum((t1 + t2) * Vt, -1)
            + eps_q + bias_term)


def V1_along(ctrl: Controller, law: CurrentLaw, sig: dict, x_dot, nu_dot, s_dot):
    """``dV1/dt`` along any motion (any plant, any current), exactly, by one dual pass.

    ``x_dot = (s1_dot, y1_dot, psi_f_dot)`` the true error rates (e.g.
    ``ClosedLoop.error_rates``), ``nu_dot`` the plant's acceleration (..., 3), ``s_dot`` the
    target's actual speed; ``sig`` from :func:`command` (``Vu_dot`` is the estimate's rate).
    On the nominal model it equals :func:`V1_rate` (tested).
    """
    Vu, Vd = sig["Vu"], sig["Vu_dot"]
    args = (ad.Dual(sig["s1"], x_dot[0]), ad.Dual(sig["y1"], x_dot[1]),
            ad.Dual(sig["psi_f"], x_dot[2]), ad.Dual(sig["kappa"], sig["dkappa"] * s_dot),
            ad.Dual(sig["psi_c"], sig["kappa"] * s_dot), ad.Dual(Vu[..., 0], Vd[..., 0]),
            ad.Dual(Vu[..., 1], Vd[..., 1]))
    V = law.V(*args[:3], *args[4:])
    r_d = law.parts(*args)["r_d"]
    z = sig["z"]
    zdot = np.stack([nu_dot[..., 0], nu_dot[..., 1], nu_dot[..., 2] - r_d.der], -1)
    return V.der + 2.0 * ctrl.mu * np.einsum("...i,ij,...j->...", z, ctrl.P, zdot)


# ---- constants of the certificate and of the slowly-varying bound (theory.md 9.5-9.6)
@dataclass(frozen=True)
class RegionConstants:
    """Bounds on the region ``|y1| <= R_y``, ``|s1| <= R_s``, ``|kappa| <= kappa_max``,
    all headings, ``|Vu| <= r1``, ``p`` in the design range (X = |(s1, y1, e/sqrt(gamma))|,
    Z = |P^1/2 z|).

    ``W <= -b1 X^2``, ``z^T Q z >= lam Z^2``, ``|tau1| <= a_x X``, ``|tau2| <= a_z Z``,
    ``|eps_q| <= a_q X |Vu_dot|``. ``b1``, ``lam``, ``a_x`` are closed forms; ``G_max``
    (``max |grad r_d|``), ``d_max`` and ``drho_max`` are sampled (with a 10 % margin).
    """

    b1: float
    lam: float
    a_x: float
    a_z: float
    a_q: float
    G_max: float
    d_max: float
    drho_max: float
    R_y: float


def region_constants(ctrl: Controller, law: CurrentLaw, R_y: float, R_s: float,
                     kappa_max: float, samples: int = 20000, seed: int = 0) -> RegionConstants:
    """The constants of :class:`RegionConstants` (sampling as verify's C.1 check does)."""
    kin = law.kin
    rng = np.random.default_rng(seed)
    rho_max = law.sat.r1 / kin.V_d
    y = np.concatenate([np.linspace(-R_y, R_y, 4001), rng.uniform(-1, 1, samples) * R_y])
    rho = rng.uniform(-rho_max, rho_max, y.size)
    rho[:3] = [0.0, rho_max, -rho_max]
    _, d_y, d_rho, _ = law.approach(y, rho)
    d_max = 1.1 * float(np.max(np.abs(d_y)))
    drho_max = 1.1 * float(np.max(np.abs(d_rho)))
    n = samples
    s1 = rng.uniform(-R_s, R_s, n)
    y1 = rng.uniform(-R_y, R_y, n)
    y1[: n // 4] *= 0.02  # near the path, where grad r_d peaks
    psi_f = rng.uniform(-np.pi, np.pi, n)
    kappa = rng.choice([-kappa_max, 0.0, kappa_max], n)
    psi_c = rng.uniform(-np.pi, np.pi, n)
    ang = rng.uniform(-np.pi, np.pi, n)
    rv = law.sat.r1 * np.sqrt(rng.uniform(0, 1, n))
    g1, g2 = law.grad_rd(s1, y1, psi_f, kappa, psi_c, rv * np.cos(ang), rv * np.sin(ang))
    G_max = 1.1 * float(np.max(np.hypot(g1, g2)))
    b1 = min(kin.K1, kin.K2, kin.theta_a * kin.V_d * (1 - rho_max) / (R_y + kin.eps))
    lam = np.inf
    for p in np.linspace(ctrl.p_min, ctrl.p_max, 201):
        F = ctrl.vessel.A(p) + ctrl.vessel.B @ ctrl.gain(p)
        PF = ctrl.P @ F
        Q = ctrl.Kz - ctrl.mu * (PF + PF.T)
        w, U = np.linalg.eigh(ctrl.P)
        Pmh = U @ np.diag(w**-0.5) @ U.T
        lam = min(lam, float(np.linalg.eigvalsh(Pmh @ Q @ Pmh)[0]))
    w, U = np.linalg.eigh(ctrl.P)
    Ph_e3 = float(np.linalg.norm((U @ np.diag(w**0.5) @ U.T)[:, 2]))
    return RegionConstants(
        b1=float(b1), lam=lam, a_x=float(np.sqrt(1 + d_max**2 / kin.gamma)),
        a_z=2 * ctrl.mu * Ph_e3 * G_max, a_q=drho_max / (np.sqrt(kin.gamma) * kin.V_d),
        G_max=G_max, d_max=d_max, drho_max=drho_max, R_y=float(R_y))


def beta_min(rc: RegionConstants, observer: Observer) -> float:
    """Smallest weight of the observer term for which ``V_T_dot < 0`` on the region:
    ``V_T_dot <= -w^T M3 w``, ``w = (X, Z, |xi|)``, ``M3 = [[b1, 0, -(a_x + a_q k2)/2],
    [0, lam, -a_z/2], [., ., beta]] > 0`` iff ``beta > (a_x + a_q k2)^2/(4 b1) +
    a_z^2/(4 lam)`` (Schur complement)."""
    ax = rc.a_x + rc.a_q * observer.k2
    return ax**2 / (4 * rc.b1) + rc.a_z**2 / (4 * rc.lam)


def ultimate_bound(rc: RegionConstants, observer: Observer, rate: float, mu: float) -> dict:
    """Ultimate bound under a current with ``|V_c'| <= rate`` [m/s^2], ``|V_c| <= r0``.

    Observer (exact, linear): ``|V~| <= (k1/k2) rate``, ``|V_hat'| = k2 |q~| <= rate``
    (L1 norms of the nonnegative impulse responses, critically damped). Then
    ``V1_dot <= -b1 X^2 - lam Z^2 + c_X X + c_Z Z`` with ``c_X = a_x V~max + a_q rate``,
    ``c_Z = a_z V~max``; ``{V1_dot >= 0}`` lies in the ellipse centred at
    ``(c_X/(2 b1), c_Z/(2 lam))`` with ``b1 (X - .)^2 + lam (Z - .)^2 <= r^2``,
    ``r^2 = c_X^2/(4 b1) + c_Z^2/(4 lam)``. ``V_res`` is the maximum of the convex
    ``X^2/2 + mu Z^2`` on it (on its boundary: 20001 angles, plus the largest change between
    two of them, so never below the maximum); ultimately ``|y1| <= sqrt(2 V_res)`` [m].
    ``V_res_box`` is the cruder closed form ``X_m^2/2 + mu Z_m^2``,
    ``X_m = c_X/(2 b1) + r/sqrt(b1)``, ``Z_m = c_Z/(2 lam) + r/sqrt(lam)``.
    """
    Vt = observer.k1 / observer.k2 * rate
    return dict(V_tilde_max=float(Vt), **residual_level(rc, rc.a_x * Vt + rc.a_q * rate,
                                                        rc.a_z * Vt, mu))


def residual_level(rc: RegionConstants, cX: float, cZ: float, mu: float) -> dict:
    """The level ``V_res`` outside which ``V1_dot <= -b1 X^2 - lam Z^2 + cX X + cZ Z < 0``
    (the ellipse construction of :func:`ultimate_bound`), ``y1_max = sqrt(2 V_res)`` [m]
    and the cruder ``V_res_box``; ``cX`` [m/s], ``cZ`` [m^2/s]."""
    r = np.sqrt(cX**2 / (4 * rc.b1) + cZ**2 / (4 * rc.lam))
    x0, z0, rx, rz = cX / (2 * rc.b1), cZ / (2 * rc.lam), r / np.sqrt(rc.b1), r / np.sqrt(rc.lam)
    Xm, Zm = x0 + rx, z0 + rz
    n = 20001
    t = np.linspace(0.0, 2 * np.pi, n)
    f = 0.5 * (x0 + rx * np.cos(t)) ** 2 + mu * (z0 + rz * np.sin(t)) ** 2
    slope = Xm * rx + 2 * mu * Zm * rz  # bound on |df/dt|
    V_res = float(np.max(f) + slope * np.pi / (n - 1))
    return dict(V_res=V_res, y1_max=float(np.sqrt(2 * V_res)),
                V_res_box=float(0.5 * Xm**2 + mu * Zm**2), c_X=float(cX), c_Z=float(cZ))


# ---- construction and the observer's Lyapunov function ------------------------------
def kappa_max(path, n: int = 4001) -> float:
    """Largest ``|curvature|`` of ``path`` on ``n`` arc-length samples [1/m]."""
    return float(np.max(np.abs(path.curvature(np.linspace(0.0, path.length, n)))))


def from_spec(design_spec, ctrl: Controller, path, samples: int = 20000,
              seed: int = 0) -> CurrentLaw:
    """The law of ``design_spec`` (the spec's ``design`` section: ``current_max``,
    ``observer``, ``R_y``, ``R_s``) for ``ctrl``, with ``beta = 2 beta_min`` on the region
    ``|y1| <= R_y``, ``|s1| <= R_s``, ``|kappa| <= kappa_max(path)``."""
    r0 = float(design_spec.current_max)
    ob = design_spec.observer
    bo = bias_mod.BiasObserver.from_spec(design_spec.bias_observer, ctrl.vessel.tau_max)
    law = CurrentLaw(ctrl.kin, Saturation(r0, 1.2 * r0),
                     Observer.from_bandwidth(ob.bandwidth, ob.zeta), bias=bo)
    rc = region_constants(ctrl, law, design_spec.R_y, design_spec.R_s, kappa_max(path),
                          samples, seed)
    return with_weights(ctrl, law, rc)


def with_weights(ctrl: Controller, law: CurrentLaw, rc: RegionConstants) -> CurrentLaw:
    """``law`` with ``beta = 2 beta_min`` (sec. 9.5) and, with an enabled bias observer,
    ``beta_b = 2 beta_b_min`` (sec. 9.11) on the region of ``rc``."""
    beta = 2.0 * beta_min(rc, law.observer)
    bb = 0.0
    if law.bias is not None and law.bias.enabled:
        bb = 2.0 * bias_mod.beta_b_min(rc, law.observer.k2, beta,
                                       bias_mod.coupling_constant(ctrl, law.bias))
    return replace(law, beta=beta, beta_b=bb)


def observer_energy(observer: Observer, q, q_hat, V_c, V_hat, q_dot, q_hat_dot, V_c_dot,
                    V_hat_dot):
    """``(W_o, W_o_dot)``: ``W_o = sum_i xi_i^T P_o xi_i``, ``xi_i = (q_i - q_hat_i,
    V_c,i - V_hat_i)`` [m^2 .. ] and its exact rate along the given motion (all (..., 2));
    for a constant current ``W_o_dot = -|xi|^2``."""
    P = observer.P
    a, b = q - q_hat, V_c - V_hat
    da, db = q_dot - q_hat_dot, V_c_dot - V_hat_dot
    W = np.sum(P[0, 0] * a * a + 2 * P[0, 1] * a * b + P[1, 1] * b * b, -1)
    Wd = 2 * np.sum(P[0, 0] * a * da + P[0, 1] * (da * b + a * db) + P[1, 1] * b * db, -1)
    return W, Wd
