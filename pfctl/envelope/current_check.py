"""Solver-free recheck of the current law's envelope ``{V_T <= c}`` and the run inside it
(docs/theory.md sec. 6.10.11). No I/O."""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import current as current_mod
from .current_env import CurrentEnvelope, state_from_errors
from .level import _model, applied, recheck_verdict


def _ball(rng, n, dim, boundary):
    x = rng.standard_normal((n, dim))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return x if boundary else x * rng.random((n, 1)) ** (1.0 / dim)


def _sqrtm_inv(A):
    w, U = np.linalg.eigh(A)
    return U @ np.diag(w**-0.5) @ U.T


def recheck(env: CurrentEnvelope, design, vessel, path, law, allocator=None,
            samples: int = 20000, seed: int = 0, level: float | None = None) -> dict:
    """Sample the boundary and interior of ``{V_T <= c}`` in all ten coordinates
    ``(s1, y1, e, z, q~, V~)`` with a true constant current drawn in ``|V_c| <= current_max``
    (the estimate ``V_hat = V_c - V~``, the law's ``Vu = S(V_hat)``) at random targets,
    and check through :func:`pfctl.current.command` and the real allocation:
    ``thrust`` (no sample saturated, sampled maximum below the certified bound),
    ``invariance`` (``V_T_dot < 0`` on the boundary), ``decrease`` (``<= 0`` inside),
    speed range, region, wrap and ``states`` (errors and ``V_T`` as built).
    ``V_T_dot = V1_along - beta |xi|^2``: ``V1``'s exact rate along the true motion (true
    current, the applied force on the model) and ``W_o' = -|xi|^2``."""
    c = env.level if level is None else float(level)
    if not c > 0:
        raise ValueError("envelope recheck: the level is 0 (nothing is certified)")
    m = _model(design, vessel, law, allocator)
    ctrl, mu, claw, beta = m.ctrl, m.ctrl.mu, env.claw, env.beta
    rng = np.random.default_rng(seed)
    Pmh, Pomh = _sqrtm_inv(design.P), _sqrtm_inv(env.Po)
    r0 = env.current_max
    res: dict[str, Any] = dict(
        level=c, samples=0, saturated=0, thrust_max=0.0,
        thrust_bound=float(env.thrust_bound.max()), boundary_V_T_dot_max=-np.inf,
        interior_V_T_dot_max=-np.inf, u_outside=0, region_outside=0, wrapped=0,
        errors_mismatch=0.0, V_T_relative_error=0.0)
    for kappa in sorted(set(env.curvatures)):
        segs = np.flatnonzero(np.isclose(path.k, kappa))
        for boundary in (True, False):
            n = samples
            nb = 6 if env.beta_b > 0 else 0   # the bias observer's errors (e, g) per axis
            zeta = _ball(rng, n, 10 + nb, boundary)
            if boundary:  # a third with the estimates converged (xi = 0): the box's case
                k3 = n // 3
                zeta[:k3, 6:] = 0.0
                zeta[:k3] /= np.linalg.norm(zeta[:k3], axis=1, keepdims=True)
            j = rng.choice(segs, n)
            s = path.s0[j] + path.seg_len[j] * (0.02 + 0.96 * rng.random(n))
            r = np.sqrt(2 * c)
            s1, y1, e = r * zeta[:, 0], r * zeta[:, 1], np.sqrt(law.gamma) * r * zeta[:, 2]
            z = np.sqrt(c / mu) * zeta[:, 3:6] @ Pmh.T
            w = np.sqrt(c / beta)  # per NED axis i: xi_i = w P_o^-1/2 (zeta_q_i, zeta_V_i)
            xi_x = w * np.stack([zeta[:, 6], zeta[:, 8]], -1) @ Pomh.T
            xi_y = w * np.stack([zeta[:, 7], zeta[:, 9]], -1) @ Pomh.T
            q_t = np.stack([xi_x[:, 0], xi_y[:, 0]], -1)
            V_t = np.stack([xi_x[:, 1], xi_y[:, 1]], -1)
            ang = rng.uniform(0, 2 * np.pi, n)
            rad = r0 * np.sqrt(rng.random(n))
            if boundary:
                rad[n // 3: 2 * (n // 3)] = r0  # the current's own boundary too
            V_c = np.stack([rad * np.cos(ang), rad * np.sin(ang)], -1)
            V_hat = V_c - V_t
            Vu = np.stack([np.asarray(a, float) for a in claw.sat.apply(V_hat[:, 0],
                                                                        V_hat[:, 1])], -1)
            eta, nu = state_from_errors(claw, path, s, s1, y1, e, z, Vu)
            q_hat = eta[:, :2] - q_t
            e_b = g_b = np.zeros((n, 3))
            if nb:
                wb, Pbmh = np.sqrt(c / env.beta_b), _sqrtm_inv(env.Pb)
                xb = [wb * np.stack([zeta[:, 10 + i], zeta[:, 13 + i]], -1) @ Pbmh.T
                      for i in range(3)]
                e_b = np.stack([x[:, 0] for x in xb], -1)
                g_b = np.stack([x[:, 1] for x in xb], -1)
            sig = current_mod.command(ctrl, claw, eta, nu, s, q_hat, V_hat, path, grad=False,
                                      nu_hat=nu - e_b, b_hat=-g_b)
            res["errors_mismatch"] = max(res["errors_mismatch"], float(np.max(np.abs(
                np.stack([sig["s1"] - s1, sig["y1"] - y1, sig["e"] - e])))))
            tau_cmd = sig["tau_cmd"]
            frac = np.max(np.abs(tau_cmd @ m.T_pinv.T) / m.f_max, axis=1)
            sat, nu_dot = applied(vessel, allocator, tau_cmd, nu)
            # true error rates: the law's kinematics with the true current (path frame)
            cs_t, cy_t = claw.frame(sig["psi_c"], V_c[:, 0], V_c[:, 1])
            x_dot = law.kinematics(sig["s1"], sig["y1"], sig["psi_f"], sig["kappa"],
                                   sig["s_dot"], nu)
            x_dot = (x_dot[0] + cs_t, x_dot[1] + cy_t, x_dot[2])
            V1dot = current_mod.V1_along(ctrl, claw, sig, x_dot, nu_dot, sig["s_dot"])
            xi2 = np.sum(q_t**2 + V_t**2, -1)
            # constant currents and, on the nominal model, the bias 0: W' = -|xi|^2
            VTd = V1dot - beta * xi2 - env.beta_b * np.sum(e_b**2 + g_b**2, -1)
            V_T = (current_mod.V1(ctrl, claw, sig) + beta * env.W_o(q_t, V_t)
                   + env.beta_b * env.W_b(e_b, g_b))
            res["V_T_relative_error"] = max(res["V_T_relative_error"], float(
                np.max(np.abs(V_T - c * np.sum(zeta**2, axis=1)))) / c)
            key = "boundary_V_T_dot_max" if boundary else "interior_V_T_dot_max"
            scale = np.abs(VTd).max() + 1e-300
            res[key] = max(res[key], float(np.max(VTd / scale)))
            res["samples"] += n
            res["saturated"] += int(sat.sum())
            if frac.max() > res["thrust_max"]:
                i = int(np.argmax(frac))
                res["thrust_max"] = float(frac.max())
                res["worst"] = dict(s1=float(s1[i]), y1=float(y1[i]), heading_error=float(e[i]),
                                    z=z[i].tolist(), V_c=V_c[i].tolist(), V_hat=V_hat[i].tolist(),
                                    kappa=float(kappa))
            res["u_outside"] += int(np.sum((nu[:, 0] < ctrl.p_min) | (nu[:, 0] > ctrl.p_max)))
            res["region_outside"] += int(np.sum((np.abs(y1) > m.R_y) | (np.abs(s1) > m.R_s)))
            res["wrapped"] += int(np.sum(np.abs(sig["psi_f"]) >= np.pi))
    return recheck_verdict(res, c, "V_T")


def run_V_T(env: CurrentEnvelope, sim: dict) -> np.ndarray:
    """``V_T = V1 + beta W_o`` along a recorded run [m^2], from its ``V1``, the truth
    position and current and the observer's states (not the recorded ``V_T``)."""
    q_t = np.asarray(sim["eta"], float)[:, :2] - np.asarray(sim["q_hat"], float)
    V_t = np.asarray(sim["Vc"], float) - np.asarray(sim["Vc_hat"], float)
    out = np.asarray(sim["V1"], float) + env.beta * env.W_o(q_t, V_t)
    if env.beta_b > 0:  # the bias observer's errors from its states (bias 0: nominal)
        xc = np.asarray(sim["xc"], float)
        out = out + env.beta_b * env.W_b(np.asarray(sim["nu"], float) - xc[:, 6:9],
                                         -xc[:, 9:12])
    return out
