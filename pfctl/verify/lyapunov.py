"""Along-trajectory checks of ``V1`` and the performance of a run (docs/theory.md sec. 6).

Certified case (feedforward law, nominal plant, no current): ``V1dot <= tol`` at every
unsaturated sample inside the speed range. Otherwise the theory gives only a residual
level. In the weighted norms ``X = |(s1, y1, e/sqrt(gamma))|`` and ``Z = |P^1/2 z|``,
``V1 = X^2/2 + mu Z^2`` exactly and, on the region ``|y1| <= R``,

    V1dot <= -b1(R) X^2 - lam Z^2 + a1 X Z + a0 Z + c1 X

with ``b1(R) = min(K1, K2, theta_a V_d/(R + eps))``,
``lam = min_p lambda_min(P^-1/2 (Kz - mu (P F + F^T P)) P^-1/2)``; for the paper law
``a1 = 2 mu g b2 max(1, sqrt(gamma))``, ``a0 = 2 mu g b3`` (``g = max_p |P^1/2 F|``); model
error adds ``2 mu d_max`` to ``a0`` (``d_max`` the largest ``|P^1/2 (nu_dot_true -
nu_dot_model)|`` on the run); a current ``V_c`` gives
``c1 = |V_c| sqrt(2 + delta'_max^2/gamma)``. ``V_res(R)`` is the largest ``V1`` on the set
where that bound is >= 0. Since ``V1 >= y1^2/2``, the level set ``V1 <= V_res(R)`` lies in
``|y1| <= sqrt(2 V_res(R)) = R'``; if ``R' < R`` the argument repeats on the smaller region
(nested regions, each with its larger ``b1``). Each sample is checked against the level of
the smallest region that contains it: ``V1dot < 0`` must hold wherever ``V1`` exceeds it.
Ultimately ``|y1| <= sqrt(2 V_res)`` for the last region.
"""

from __future__ import annotations

import numpy as np

from .checks import BOUNDED, FAIL, PASS, Check


def residual_level(b1, lam, a1, a0, c1, cx, cz, n=20001) -> float:
    """Largest ``V1 = cx X^2 + cz Z^2`` where ``-b1 X^2 - lam Z^2 + a1 X Z + a0 Z + c1 X >= 0``
    (``X, Z >= 0``); inf when the quadratic part is not negative definite.

    Rays are cast in the rescaled plane ``(sqrt(b1) X, sqrt(lam) Z)``, where the quadratic
    part is round, then the best ray is refined by golden section, so that a peak between
    rays (``b1 << lam``) is not missed.
    """
    if b1 <= 0 or lam <= 0 or a1 >= 2 * np.sqrt(b1 * lam):
        return float("inf")
    sb, sl = np.sqrt(b1), np.sqrt(lam)

    def level(th):
        c, s = np.cos(th), np.sin(th)
        q = 1.0 - a1 * c * s / (sb * sl)
        rho = np.maximum(a0 * s / sl + c1 * c / sb, 0.0) / q
        return rho**2 * (cx * c**2 / b1 + cz * s**2 / lam)

    th = np.linspace(0.0, np.pi / 2, n)
    vals = level(th)
    j = int(np.argmax(vals))
    lo, hi = th[max(j - 1, 0)], th[min(j + 1, n - 1)]
    for _ in range(80):
        a = hi - 0.618033988749895 * (hi - lo)
        b = lo + 0.618033988749895 * (hi - lo)
        if level(a) > level(b):
            hi = b
        else:
            lo = a
    return float(max(vals[j], level(0.5 * (lo + hi))))


def intervals(mask: np.ndarray, t: np.ndarray) -> list[tuple[float, float]]:
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = t[i]
        if not m and start is not None:
            out.append((float(start), float(t[i - 1])))
            start = None
    if start is not None:
        out.append((float(start), float(t[-1])))
    return out


def check_trajectory(sim: dict, sim_attrs: dict, design, spec, A_of_theta, grid,
                     B_of_theta=None) -> Check:
    """The along-trajectory ``V1`` check, certified or bounded as the case requires."""
    from .lmi_grid import closed_loop_F

    name = "V1 along trajectory"
    t, V1, V1dot, sat = sim["t"], sim["V1"], sim["V1dot"], sim["saturated"].astype(bool)
    s_sim = spec.simulation
    if not np.all(np.isfinite(V1dot)):
        return Check(name, FAIL, None, "-", "no Lyapunov function recorded (controller "
                     f"{s_sim.controller!r} has no certificate)", {})
    cur = s_sim.plant.current.speed
    certified = (s_sim.law == "feedforward" and s_sim.plant.model == "nominal" and cur == 0)
    n_sat = int(sat.sum())
    sat_info = {"saturated_samples": n_sat, "saturated_fraction": float(sat.mean()),
                "saturated_intervals": intervals(sat, t)[:20]}
    if n_sat == len(t):
        return Check(name, FAIL, None, "whole run", "thrusters saturated throughout: "
                     "the certificate covers no sample", sat_info)
    p_min, p_max = design.p_range
    u = sim["nu"][:, 0]
    outside = (u < p_min) | (u > p_max)
    sat_info["outside_range_samples"] = int(outside.sum())
    jumps = _curvature_jumps(sim)
    if jumps.any():
        j_idx = np.flatnonzero(jumps)
        rise = V1[np.minimum(j_idx + 1, len(V1) - 1)] - V1[j_idx]
        sat_info["curvature_jumps"] = int(jumps.sum())
        sat_info["max_V1_rise_at_jumps"] = float(max(rise.max(), 0.0))
    ok = ~sat & ~outside
    if not ok.any():
        return Check(name, FAIL, None, "whole run", "no sample inside the certificate "
                     "(saturated or surge speed outside the design range)", sat_info)
    scale = float(np.max(np.abs(V1dot[ok]))) + 1e-300
    tol = spec.verify.rtol * scale
    at = design.attrs
    if certified:
        viol = V1dot[ok] - tol
        j = int(np.argmax(viol))
        tj = float(t[ok][j])
        passed = viol[j] <= 0
        return Check(name, PASS if passed else FAIL, float(-V1dot[ok][j] / scale),
                     f"t={tj:.1f} s",
                     f"V1dot <= {spec.verify.rtol:g} max|V1dot| at {int(ok.sum())} "
                     f"samples ({n_sat} saturated, {int(outside.sum())} outside the "
                     "speed range excluded)"
                     + (f"; V1 jumps at {int(jumps.sum())} curvature joints"
                        if jumps.any() else ""),
                     {"tolerance": tol, **sat_info})
    # bounded case: weighted norms X = |(s1, y1, e/sqrt(gamma))| (V = X^2/2) and
    # Z = |P^1/2 z| (mu Z^2 = mu z^T P z), so that V1 = X^2/2 + mu Z^2 exactly.
    F = closed_loop_F(design, A_of_theta, grid, B_of_theta)
    P, Kz, mu = design.P, design.Kz_law, float(at["mu"])
    w, U = np.linalg.eigh(P)
    Ph, Pmh = U @ np.diag(np.sqrt(w)) @ U.T, U @ np.diag(1 / np.sqrt(w)) @ U.T
    PF = P @ F
    Q = Kz - mu * (PF + np.swapaxes(PF, -1, -2))
    Qp = Pmh @ (0.5 * (Q + np.swapaxes(Q, -1, -2))) @ Pmh
    lam = float(np.min(np.linalg.eigvalsh(Qp)[:, 0]))
    g = spec.guidance
    a1 = a0 = 0.0
    if s_sim.law == "paper":
        gp = float(np.max(np.linalg.norm(Ph @ F, ord=2, axis=(1, 2))))
        a1 = 2 * mu * gp * at["b2"] * max(1.0, np.sqrt(g.gamma))
        a0 = 2 * mu * gp * at["b3"]
    dP = float(sim_attrs.get("model_mismatch_max", 0.0))
    # The controller's phi_dot ignores the current: the true one differs by the derivative
    # of r_d along the current seen in the path frame (largest on the run).
    dphi = float(sim_attrs.get("current_phi_dot_max", 0.0))
    a0 += 2 * mu * (dP + float(np.linalg.norm(Ph[:, 2])) * dphi)
    c1 = cur * np.sqrt(2 + at["ddelta_max"] ** 2 / g.gamma)
    Vd = float(np.hypot(g.u_d, g.v_d))

    def vres(R):
        b1w = min(g.K1, g.K2, g.theta_a * Vd / (R + g.eps))
        return residual_level(b1w, lam, a1, a0, c1, 0.5, mu)

    regions = [float(at["R_y"])]
    levels = [vres(regions[0])]
    while np.isfinite(levels[-1]) and len(regions) < 60:
        R_next = float(np.sqrt(2 * levels[-1]))
        if R_next >= regions[-1] * (1 - 1e-3):
            break
        regions.append(R_next)
        levels.append(vres(R_next))
    Vres = levels[-1]
    detail = {"V_res": Vres, "y1_ultimate_bound": float(np.sqrt(2 * Vres)),
              "lambda_Q": lam, "a1": a1, "a0": a0, "c1": c1, "model_mismatch_max": dP,
              "current_phi_dot_max": dphi,
              "regions": regions, "levels": levels, **sat_info}
    if not np.isfinite(levels[0]):
        return Check(name, FAIL, None, "-", "no residual level: the bound on V1dot is not "
                     f"negative at large errors (lambda_Q = {lam:.3g})", detail)
    ay = np.abs(sim["errors"][:, 1])
    inside = ay <= regions[0]
    R = np.asarray(regions)
    k = np.array([np.flatnonzero(R >= a)[-1] if a <= R[0] else 0 for a in ay])
    threshold = np.asarray(levels)[k]
    above = ok & inside & (V1 > threshold)
    detail["outside_region_samples"] = int((~inside).sum())
    bound_txt = (f"ultimate |y1| <= {np.sqrt(2 * Vres):.3g} m (V_res = {Vres:.3g} m^2, "
                 f"{len(regions)} nested regions)")
    if not above.any():
        return Check(name, BOUNDED, float(Vres), "-",
                     f"V1 below the residual levels at every sample; {bound_txt}", detail)
    viol = V1dot[above] - tol
    j = int(np.argmax(viol))
    tj = float(t[above][j])
    status = BOUNDED if viol[j] < 0 else FAIL
    return Check(name, status, float(-V1dot[above][j] / scale), f"t={tj:.1f} s",
                 f"V1dot < 0 where V1 > V_res ({int(above.sum())} samples); {bound_txt}",
                 detail)


def _curvature_jumps(sim: dict) -> np.ndarray:
    """True at sample i when the path curvature changes between samples i and i+1."""
    k = sim.get("kappa")
    out = np.zeros(len(sim["t"]), bool)
    if k is not None and len(k) > 1:
        out[:-1] = np.abs(np.diff(k)) > 1e-12
    return out


def check_derivative(sim: dict, rtol: float) -> Check:
    """Recorded ``V1dot`` against the recorded ``V1``: over every pair of sample intervals,
    ``V1(t_k+1) - V1(t_k-1)`` against Simpson's rule on ``V1dot`` (docs/theory.md sec. 6.6).

    The integral form of a numerical derivative: Simpson's error is ``h^5/90 |d5 V1|``,
    where a central difference errs by ``h^2/6 |d3 V1|``, which at 2 Hz is a few per cent
    wherever ``V1dot`` turns within seconds (bounded runs with a current).
    """
    name = "V1dot vs numerical derivative"
    t, V1, V1dot = sim["t"], sim["V1"], sim["V1dot"]
    if not (np.all(np.isfinite(V1)) and np.all(np.isfinite(V1dot))):
        return Check(name, FAIL, None, "-", "no Lyapunov function recorded (no certificate "
                     "to check)", {})
    if len(t) < 5:
        return Check(name, FAIL, None, "-", f"too few samples ({len(t)}) to differentiate",
                     {})
    psi = sim["errors"][:, 2]
    sat = sim["saturated"].astype(bool)
    jump = np.zeros(len(t), bool)
    wrap = np.abs(np.diff(psi)) > np.pi
    jump[1:] |= wrap
    jump[:-1] |= wrap
    edge = np.zeros(len(t), bool)
    chg = np.diff(sat.astype(int)) != 0
    edge[1:] |= chg
    edge[:-1] |= chg
    # phi_dot jumps where the path curvature jumps and where y1 changes sign (delta has
    # |y1| in it: its second derivative jumps), so V1dot does too: not smooth there.
    y1s = np.sign(sim["errors"][:, 1])
    kj = _curvature_jumps(sim)
    kj[:-1] |= y1s[:-1] != y1s[1:]
    for shift in (0, 1, 2):  # the rule spans two intervals
        edge[shift:] |= kj[: len(kj) - shift]
    edge[:-1] |= kj[1:]
    use = ~(jump | edge)
    use[[0, -1]] = False
    # Relative to the local size of V1dot (a window of +-5 samples), so that a zero
    # crossing of V1dot does not count as a large relative error.
    ref = float(np.max(np.abs(V1dot[use]))) if use.any() else 1.0
    pad = np.pad(np.abs(V1dot), 5, mode="edge")
    local = np.max(np.lib.stride_tricks.sliding_window_view(pad, 11), axis=1)
    # Simpson's rule on [t_k-1, t_k+1] for steps h0, h1 (the last sample of a run ended by
    # an event is off the output grid).
    h0, h1 = t[1:-1] - t[:-2], t[2:] - t[1:-1]
    H = h0 + h1
    f0, f1, f2 = V1dot[:-2], V1dot[1:-1], V1dot[2:]
    integral = H / 6.0 * ((2.0 - h1 / h0) * f0 + H**2 / (h0 * h1) * f1 + (2.0 - h0 / h1) * f2)
    # Floor: 1e-3 of the largest |V1dot| of the run (interpolation noise of the samples).
    err = np.zeros(len(t))
    err[1:-1] = np.abs(V1[2:] - V1[:-2] - integral) / (H * np.maximum(local[1:-1],
                                                                       1e-3 * ref))
    err[~use] = 0.0
    j = int(np.argmax(err))
    ok = err[j] <= rtol
    return Check(name, PASS if ok else FAIL, float(rtol - err[j]), f"t={t[j]:.1f} s",
                 f"max relative difference {err[j]:.2e} (tolerance {rtol:g}) at "
                 f"{int(use.sum())} samples", {"max_rel_error": float(err[j])})


def performance(sim: dict, sim_attrs: dict) -> Check:
    t, y1 = sim["t"], np.abs(sim["errors"][:, 1])
    tau, cap = sim["tau"], np.asarray(sim_attrs["tau_max"], float)

    def settle(level):
        above = np.flatnonzero(y1 > level)
        if above.size == 0:
            return 0.0
        return float(t[above[-1] + 1]) if above[-1] + 1 < len(t) else None

    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    thrust = sim.get("thrust")
    fmax = np.asarray(sim_attrs.get("thrust_max", []), float)
    peak_thr = (float(np.max(np.abs(thrust) / fmax))
                if thrust is not None and thrust.size and fmax.size else None)
    m = {"final_abs_y1": float(y1[-1]), "rms_y1": float(np.sqrt(np.mean(y1**2))),
         "settling_time_5m": settle(5.0), "settling_time_1m": settle(1.0),
         "peak_force_over_capacity": float(np.max(np.abs(tau) / cap)),
         "peak_thrust_over_limit": peak_thr,
         "time_saturated": float(sim["saturated"].sum() * dt),
         "run_status": sim_attrs.get("status"), "message": sim_attrs.get("message")}
    diverged = sim_attrs.get("status") != "completed"
    s5, s1 = m["settling_time_5m"], m["settling_time_1m"]
    fmt = lambda v: "never" if v is None else f"{v:.0f} s"  # noqa: E731
    summary = (f"final |y1| {m['final_abs_y1']:.3g} m, settles to 5 m at {fmt(s5)}, to 1 m "
               f"at {fmt(s1)}, peak force/capacity {m['peak_force_over_capacity']:.2f}, "
               f"saturated {m['time_saturated']:.0f} s")
    if diverged:
        summary = f"run diverged: {sim_attrs.get('message')}"
    return Check("performance", FAIL if diverged else PASS, None,
                 f"t_end={t[-1]:.0f} s", summary, m)
