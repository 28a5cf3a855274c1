"""The exported law as plain numbers: what every format (C, JSON, ROS 2) carries.

The numbers are read off the objects pfctl simulates with (:func:`pfctl.simulate.build_loop`:
the :class:`pfctl.control.Controller`, its :class:`pfctl.guidance.KinematicLaw`, the built
:class:`pfctl.vessel.Vessel` and :class:`pfctl.paths.Path`), never recomputed or typed in,
so a change of the design model flows through to the exported controller. No I/O.

Layout (``docs/export.md``): the controller states ``xc = [s, k0]`` (the virtual target's
arc length [m] and the heading branch, a constant set by ``pfctl_init``); for
``feedforward_current`` ``xc = [s, k0, q_hat_x, q_hat_y, V_hat_x, V_hat_y, nu_hat_u,
nu_hat_v, nu_hat_r, b_hat_u, b_hat_v, b_hat_r]`` (the observer states of
:data:`pfctl.current.STATE_NAMES` after ``k0``) with the section ``current`` (saturation
radii, observer gains, the force-bias observer's ``bias_enabled``, ``l1``, ``l2``,
``f0_*``); matrices are 3x3 nested lists, rows first; SI units
and radians.
"""

from __future__ import annotations

import numpy as np

FORMAT = "pfctl-controller/1"
STATES = ("s", "k0")
"""Names of the controller states ``xc``, in order: ``s`` first, then the heading branch
``k0`` (rate 0: ``psi_f = psi - psi_c^lift(s) - 2 pi k0``, docs/theory.md sec. 3.5),
estimator states after."""

CLOSEST = dict(resolution=1.0, min_points=200, max_points=200000, golden_iterations=60,
               golden_ratio=0.618033988749895)
"""The search of :meth:`pfctl.paths.Path.closest` (its defaults), used by ``pfctl_init``."""

RULES = {
    "path_errors": "[s1, y1] = R(psi_c)^T ([x, y] - p(s)), psi_f = psi - psi_c_lift(s) "
                   "- 2 pi k0 (not wrapped; psi = eta[2] the continuous heading, k0 = "
                   "xc[1]); closed path: n = floor(s / length), psi_c_lift(s) = "
                   "psi_c(s - n length) + n (h0[-1] + kappa[-1] seg_len[-1] - h0[0]) with "
                   "the segment looked up on s - n length; open path: psi_c_lift = psi_c",
    "heading_branch": "at the start, k0 = floor((psi0 - psi_c_lift(s0) + pi) / (2 pi)); "
                      "xc_dot[1] = 0",
    "start": "pfctl_init(eta, nu) from the first measurement: s0 = the closest path point "
             "to (eta[0], eta[1]) (section init), k0 as heading_branch; feedforward_current "
             "also q_hat = (eta[0], eta[1]), V_hat = 0, nu_hat = nu, b_hat = 0; other laws "
             "do not use nu",
    "path_lookup": "closed: s <- mod(s, length); open: s <- clip(s, 0, length); segment i "
                   "= last with s0[i] <= s; sig = s - s0[i]; half = kappa_i sig / 2; "
                   "p = [x0_i, y0_i] + sig sinc(half) [cos(h0_i + half), sin(h0_i + half)]; "
                   "psi_c = h0_i + kappa_i sig; kappa = kappa_i; dkappa/ds = 0",
    "target": "s_dot = K1 s1 + u_d cos psi_f - v_d sin psi_f; on an open path s_dot = 0 "
              "when s >= length and s_dot > 0 or s <= 0 and s_dot < 0",
    "approach": "delta = -beta + approach_sign asin(theta_a y1 / (|y1| + eps))",
    "yaw_rate": "r_d = kappa s_dot + delta'(y1) y1_dot_d - K2 e - gamma y1 V_d sigma, "
                "e = psi_f - delta, y1_dot_d = -kappa s_dot s1 + u_d sin psi_f + v_d cos "
                "psi_f, sigma = cos((psi_f + delta)/2 + beta) sinc(e/2)",
    "phi": "phi = [u_d, v_d, r_d]; phi_dot = [0, 0, d r_d/dt] along the measured nu "
           "(exact total derivative)",
    "coupling": "L = [s1 cos psi_f + g_y sin psi_f, -s1 sin psi_f + g_y cos psi_f, "
                "e/gamma], g_y = y1 - e delta'(y1)/gamma",
    "scheduling": "p = clip(nu[0], p_min, p_max); lam = (p - p_min)/(p_max - p_min); "
                  "W(p) = (1 - lam) W_min + lam W_max (linear); K(p) = W(p) P",
    "feedforward": "u = K(p) z + B_inv (phi_dot - A(p) phi - (P_inv_Kz z + P_inv L)/(2 mu)), "
                   "z = nu - phi, A(p) = -M_inv (D0 + p D1)",
    "paper": "u = K(p) nu + B_inv (phi_dot - (P_inv_Kz z + P_inv L)/(2 mu)), z = nu - phi",
    "tau": "tau_cmd = B_u u (before allocation and saturation)",
    "current_law": "feedforward_current only (docs/theory.md sec. 9): observer q_hat' = "
                   "R(psi) [u, v] + V_hat + k1 (q - q_hat), V_hat' = k2 (q - q_hat); "
                   "Vu = S(V_hat), S(V) = sigma(|V|) V/|V|, sigma(r) = r (r <= r0), r0 + "
                   "(r1 - r0) tanh((r - r0)/(r1 - r0)); (c_s, c_y) = R(psi_c)^T Vu, rho = "
                   "c_y/V_d; s_dot = K1 s1 + u_d cos psi_f - v_d sin psi_f + c_s; sg = "
                   "theta_a y1/(|y1| + eps), a = (rho + sg)/(1 + rho sg), delta = -beta - "
                   "asin(a); r_d = kappa s_dot + delta_y y1_dot_d - delta_rho kappa s_dot "
                   "c_s/V_d - K2 e - gamma y1 V_d sigma, y1_dot_d with + c_y; phi_dot along "
                   "the estimated motion (measured nu, Vu for the current, Vu' = DS V_hat'); "
                   "law: feedforward; pfctl_step advances the observer exactly over dt "
                   "with q and R(psi) [u, v] held. Force-bias observer (sec. 9.11, "
                   "bias_enabled = 1): tau_cmd = B_u u - S_b(M b_hat), S_b per axis f (|f| "
                   "<= f0), sign(f) (f0 + w tanh((|f| - f0)/w)) beyond, w = 0.2 f0; "
                   "nu_hat' = M_inv (tau_cmd - (D0 + nu[0] D1) nu) + b_hat + l1 (nu - "
                   "nu_hat), b_hat' = l2 (nu - nu_hat); pfctl_init(eta, nu): nu_hat = nu, "
                   "b_hat = 0; pfctl_step advances it exactly with nu and tau held; "
                   "bias_enabled = 0: its states are frozen and b_hat is not used",
}
"""The equations, stated in every format (docs/theory.md sec. 3-4)."""


def _m(a) -> list:
    return [[float(x) for x in row] for row in np.asarray(a, float)]


def _v(a) -> list:
    return [float(x) for x in np.asarray(a, float).ravel()]


def law_numbers(loop, R_y: float, R_s: float) -> dict:
    """Every number needed to evaluate the law of a closed loop.

    Parameters
    ----------
    loop : pfctl.closedloop.ClosedLoop
        From :func:`pfctl.simulate.build_loop` (the Kaminer controller).
    R_y, R_s : float
        The region ``|y1| <= R_y``, ``|s1| <= R_s`` on which C.1's constants are
        certified (design attributes ``R_y``, ``R_s``) [m].

    Returns
    -------
    dict
        Plain floats, bools and strings (JSON-ready), keys in reading order.
    """
    ctrl, path, ves = loop.controller, loop.path, loop.vessel
    kin = ctrl.kin
    claw = getattr(loop, "current_law", None)
    extra = {}
    states = list(STATES)
    if claw is not None:
        from ..current import STATE_NAMES

        states = [*STATES, *STATE_NAMES[1:]]
        bo = claw.bias
        on = bo is not None and bo.enabled
        f0 = bo.f0 if bo is not None else (1.0, 1.0, 1.0)
        extra = {"current": {"r0": float(claw.sat.r0), "r1": float(claw.sat.r1),
                             "k1": float(claw.observer.k1), "k2": float(claw.observer.k2),
                             "bias_enabled": 1.0 if on else 0.0,
                             "l1": float(bo.l1) if on else 0.0,
                             "l2": float(bo.l2) if on else 0.0,
                             "f0_X": float(f0[0]), "f0_Y": float(f0[1]),
                             "f0_N": float(f0[2])}}
    return {
        "law": ctrl.law,
        "states": states,
        "guidance": {"K1": float(kin.K1), "K2": float(kin.K2), "theta_a": float(kin.theta_a),
                     "eps": float(kin.eps), "gamma": float(kin.gamma), "u_d": float(kin.u_d),
                     "v_d": float(kin.v_d), "approach_sign": float(kin.sign),
                     "beta": kin.beta, "V_d": kin.V_d},
        "path": {"closed": bool(path.closed), "length": path.length,
                 "s0": _v(path.s0), "seg_len": _v(path.seg_len), "x0": _v(path.x0),
                 "y0": _v(path.y0), "h0": _v(path.h0), "kappa": _v(path.k)},
        "scheduling": {"p_min": float(ctrl.p_min), "p_max": float(ctrl.p_max)},
        "gains": {"W_min": _m(ctrl.W_ends[0]), "W_max": _m(ctrl.W_ends[1]), "P": _m(ctrl.P),
                  "P_inv": _m(ctrl.Pinv), "Kz": _m(ctrl.Kz), "P_inv_Kz": _m(ctrl.PinvKz),
                  "mu": float(ctrl.mu)},
        "model": {"M": _m(ves.M), "M_inv": _m(ves.Minv), "D0": _m(ves.D(0.0)),
                  "D1": _m(ves.D1), "B_u": _m(ves.B_u), "B_inv": _m(ctrl.Binv)},
        "limits": {"tau_max": _v(ves.tau_max), "R_y": float(R_y), "R_s": float(R_s)},
        "init": dict(CLOSEST),
        **extra,
    }


def mirrored(numbers: dict) -> dict:
    """The same law for the path mirrored in the x axis (y -> -y), and the model and gains
    conjugated by ``T = diag(1, -1, -1)``: the frame test's other side."""
    T = np.diag([1.0, -1.0, -1.0])
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in numbers.items()}
    p = out["path"]
    p.update(y0=[-y for y in p["y0"]], h0=[-h for h in p["h0"]],
             kappa=[-k for k in p["kappa"]])
    g = out["guidance"]
    g.update(v_d=-g["v_d"], beta=-g["beta"])
    for sect in ("gains", "model"):
        for k, v in out[sect].items():
            if isinstance(v, list):
                out[sect][k] = _m(T @ np.asarray(v) @ T)
    return out
