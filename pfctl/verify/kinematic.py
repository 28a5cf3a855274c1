"""C.1 sampled densely: ``W <= -b1 |x~|^2`` on the stated region, ``|phi| <= b2 |x~| + b3``,
and the identity ``V_dot = W + L z`` against a central finite difference of ``V``."""

from __future__ import annotations

import numpy as np

from ..guidance import KinematicLaw
from .checks import FAIL, PASS, Check


def sample_region(n, R_y, R_s, rng):
    """Random states in the region plus a dense edge of |y1| near R_y (where b1 is tight)."""
    s1 = rng.uniform(-R_s, R_s, n)
    y1 = rng.uniform(-R_y, R_y, n)
    y1[: n // 10] = np.sign(y1[: n // 10]) * R_y * rng.uniform(0.99, 1.0, n // 10)
    psi = rng.uniform(-np.pi, np.pi, n)
    return s1, y1, psi


def check_c1(law: KinematicLaw, attrs: dict, n: int, seed: int) -> Check:
    name = "C.1 kinematic decrease"
    rng = np.random.default_rng(seed)
    b1, b2, b3 = attrs["b1"], attrs["b2"], attrs["b3"]
    R_y, R_s, kmax = attrs["R_y"], attrs["R_s"], attrs["kappa_max"]
    s1, y1, psi = sample_region(n, R_y, R_s, rng)
    e = psi - law.delta(y1)
    xn2 = s1**2 + y1**2 + e**2
    W = law.W(s1, y1, psi)
    slack = -(W + b1 * xn2) / np.maximum(xn2, 1e-300)  # >= 0 where C.1 holds
    j = int(np.argmin(slack))
    kappa = rng.choice([-kmax, 0.0, kmax], n)
    r_d, _, _ = law.yaw_rate(s1, y1, psi, kappa)
    phin = np.sqrt(law.u_d**2 + law.v_d**2 + r_d**2)
    pslack = (b2 * np.sqrt(xn2) + b3 - phin) / (b2 * np.sqrt(xn2) + b3)
    ok = slack[j] >= -1e-12 and pslack.min() >= -1e-12
    return Check(name, PASS if ok else FAIL, float(min(slack[j], pslack.min())),
                 f"s1={s1[j]:.3g}, y1={y1[j]:.3g}, psi_f={psi[j]:.3g}",
                 f"W <= -b1|x|^2 (b1={b1:.3g}) and |phi| <= b2|x|+b3 on {attrs['region']}, "
                 f"{n} samples",
                 {"b1": b1, "b2": b2, "b3": b3, "region": attrs["region"],
                  "worst_W_slack": float(slack[j]), "worst_phi_slack": float(pslack.min())})


def check_identity(law: KinematicLaw, attrs: dict, n: int, seed: int) -> Check:
    """``V_dot = W + L z`` at random states: both sides independent of each other.

    Left: central difference of ``V`` along the kinematics with ``nu = phi + z``.
    """
    name = "C.1 identity V_dot = W + L z"
    rng = np.random.default_rng(seed + 1)
    R_y, R_s, kmax = attrs["R_y"], attrs["R_s"], attrs["kappa_max"]
    s1, y1, psi = sample_region(n, R_y, R_s, rng)
    psi = np.clip(psi, -3.0, 3.0)  # stay clear of the wrap of psi_f at +-pi
    kappa = rng.uniform(-kmax, kmax, n)
    phi_r, sd, _ = law.yaw_rate(s1, y1, psi, kappa)
    z = rng.normal(size=(n, 3)) * np.array([0.5, 0.3, 0.01])
    nu = np.stack([law.u_d + 0 * s1, law.v_d + 0 * s1, phi_r], axis=-1) + z
    dx = np.stack(law.kinematics(s1, y1, psi, kappa, sd, nu), axis=-1)
    h = 1e-4 / np.maximum(np.linalg.norm(dx, axis=-1), 1e-12) * np.maximum(1.0, np.abs(y1))
    h = np.minimum(h, 1e-3)
    Vp = law.V(s1 + h * dx[:, 0], y1 + h * dx[:, 1], psi + h * dx[:, 2])
    Vm = law.V(s1 - h * dx[:, 0], y1 - h * dx[:, 1], psi - h * dx[:, 2])
    lhs = (Vp - Vm) / (2 * h)
    L = law.coupling(s1, y1, psi)
    rhs = law.W(s1, y1, psi) + np.einsum("ij,ij->i", L, z)
    scale = np.abs(lhs) + np.abs(rhs) + 1e-9
    rel = np.abs(lhs - rhs) / scale
    near0 = np.abs(y1) < 1e-2  # |y1| is not differentiable at 0: excluded
    rel[near0] = 0.0
    j = int(np.argmax(rel))
    ok = rel[j] < 1e-5
    return Check(name, PASS if ok else FAIL, float(1e-5 - rel[j]),
                 f"s1={s1[j]:.3g}, y1={y1[j]:.3g}, psi_f={psi[j]:.3g}",
                 f"max relative difference {rel[j]:.2e} against a finite difference, "
                 f"{n} samples", {"max_rel_error": float(rel[j])})
