"""Checks of the current-compensating law (``simulation.law: feedforward_current``,
docs/theory.md sec. 9): the certificate ``V_T = V1 + beta W_o`` along the run, the
ultimate bound under a slowly turning current, and the current estimate against the
observer's closed-form error.

``beta = 2 beta_min`` (and, with the force-bias observer, ``beta_b = 2 beta_b_min``, sec.
9.11) is recomputed here from :func:`pfctl.current.region_constants` on verify's own sample
(``verify.samples``, seed ``verify.seed + 1``), not taken from the run.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from .. import current as current_mod
from .checks import BOUNDED, FAIL, PASS, Check


def _law(spec, design, samples: int, seed: int, R_y: float | None = None):
    """``(loop, law, region constants)`` with verify's own sample."""
    from ..simulate import build_loop

    loop = build_loop(spec, design)
    law = loop.current_law
    kmax = current_mod.kappa_max(loop.path)
    rc = current_mod.region_constants(loop.controller, law, spec.design.R_y if R_y is None
                                      else R_y, spec.design.R_s, kmax, samples, seed)
    return loop, law, rc, kmax


def estimate_error(sim: dict) -> np.ndarray:
    """``|V_c - V_hat|`` per sample [m/s]."""
    return np.linalg.norm(np.asarray(sim["Vc"]) - np.asarray(sim["Vc_hat"]), axis=-1)


def observer_closed_form(observer, t, V_c0) -> np.ndarray:
    """``V~(t) = [e^{A_o t}]_{22} V_c`` (n, 2) for a constant current ``V_c0`` (2,), from
    ``q_hat(0) = q(0)``, ``V_hat(0) = 0`` (both NED axes obey the same 2 x 2 system)."""
    g = np.array([expm(observer.A * ti)[1, 1] for ti in np.asarray(t, float)])
    return g[:, None] * np.asarray(V_c0, float)


def bias_error_squared(loop, sim: dict) -> np.ndarray:
    """``|xi_b|^2 = |nu - nu_hat|^2 + |b - b_hat|^2`` per sample with the nominal model's
    bias ``b = 0`` (sec. 9.11), from the recorded ``nu`` and ``xc``."""
    law = loop.current_law
    xc = np.asarray(sim["xc"], float)
    e, g = law.bias.error(np.asarray(sim["nu"], float), xc[:, 6:9], xc[:, 9:12])
    return np.sum(e * e, -1) + np.sum(g * g, -1)


def check_current(spec, design, sim: dict, sim_attrs: dict) -> list[Check]:
    """The certificate and estimate checks of the current law: ``V_T`` along the run, the
    estimate, and the recorded ``V_T_dot`` against the recorded ``V_T`` (sec. 6.6's rule)."""
    v = spec.verify
    loop, law, rc, kmax = _law(spec, design, v.samples, v.seed + 1)
    r0 = law.sat.r0
    weighted = current_mod.with_weights(loop.controller, law, rc)
    beta, beta_b = weighted.beta, weighted.beta_b
    t = np.asarray(sim["t"], float)
    Vc = np.asarray(sim["Vc"], float)
    speed = np.linalg.norm(Vc, axis=-1)
    rate = abs(spec.simulation.plant.current.turn_rate) * float(np.max(speed))
    err = estimate_error(sim)
    y1 = np.asarray(sim["errors"])[:, 1]
    s1 = np.asarray(sim["errors"])[:, 0]
    detail = {"beta": beta, "beta_min": beta / 2, "current_max": r0,
              "current_speed_max": float(speed.max()), "current_rate": rate,
              "b1": rc.b1, "lam": rc.lam, "a_x": rc.a_x, "a_z": rc.a_z, "a_q": rc.a_q,
              "G_max": rc.G_max, "kappa_max": kmax, "beta_b": beta_b,
              "bias_observer": bool(law.bias is not None and law.bias.enabled),
              "estimate_final_error": float(err[-1]),
              "estimate_final_error_relative": float(err[-1] / max(speed[-1], 1e-12))}
    out = []
    name = "V_T along trajectory (current law)"
    sat = np.asarray(sim["saturated"], bool)
    p_min, p_max = design.p_range
    u = np.asarray(sim["nu"])[:, 0]
    ok = ~sat & (u >= p_min) & (u <= p_max)
    lag = bool(sim_attrs.get("thrust_lag", False))
    reasons = []
    if speed.max() > r0 * (1 + 1e-12):
        reasons.append(f"|V_c| = {speed.max():.3g} m/s > design.current_max = {r0:g} m/s")
    truth = spec.simulation.plant.model != "nominal"
    if truth and rate > 0:
        reasons.append("the truth plant (model error) under a turning current is not "
                       "covered by the current law's bounds")
    if lag:
        reasons.append("thruster lag is not covered")
    if rate > spec.design.current_rate_max * (1 + 1e-12):
        reasons.append(f"the current's rate {rate:.3g} m/s^2 exceeds "
                       f"design.current_rate_max = {spec.design.current_rate_max:g}")
    if rate > 0 and law.observer.k1**2 != 4 * law.observer.k2:
        reasons.append("the ultimate bound is derived for a critically damped observer "
                       "(design.observer.zeta = 1)")
    if not ok.any():
        reasons.append("no unsaturated sample inside the design speed range")
    if reasons:
        out.append(Check(name, FAIL, None, "-", "not certified: " + "; ".join(reasons),
                         detail))
    elif truth:
        out.append(_check_truth(loop, law, spec, design, sim, ok, v, detail, name))
    elif rate == 0:
        xi2 = (np.sum((np.asarray(sim["eta"])[:, :2] - np.asarray(sim["q_hat"])) ** 2, -1)
               + err**2)
        VTd = np.asarray(sim["V1dot"], float) - beta * xi2  # W_o' = -|xi|^2 (constant V_c)
        if beta_b > 0:  # W_b' = -|xi_b|^2 (constant bias; f = 0 on the nominal model)
            VTd = VTd - beta_b * bias_error_squared(loop, sim)
        scale = float(np.max(np.abs(VTd[ok]))) + 1e-300
        viol = VTd[ok] - v.rtol * scale
        j = int(np.argmax(viol))
        inside = (np.abs(y1) <= spec.design.R_y) & (np.abs(s1) <= spec.design.R_s)
        detail.update(max_V_T_dot=float(VTd[ok].max()), samples=int(ok.sum()),
                      outside_region_samples=int((~inside).sum()))
        good = viol[j] <= 0 and inside.all()
        out.append(Check(name, PASS if good else FAIL, float(-VTd[ok][j] / scale),
                         f"t={t[ok][j]:.1f} s",
                         f"V_T_dot = V1dot - beta |xi|^2"
                         f"{' - beta_b |xi_b|^2' if beta_b > 0 else ''} <= {v.rtol:g} "
                         f"max|V_T_dot| at {int(ok.sum())} samples (beta = 2 beta_min = "
                         f"{beta:.3g}"
                         f"{f', beta_b = 2 beta_b_min = {beta_b:.3g}' if beta_b > 0 else ''}"
                         f", verify's sample); {int((~inside).sum())} samples outside the "
                         f"region",
                         detail))
    else:
        ub = ultimate_bound_nested(loop, law, spec, spec.design.current_rate_max, v)
        V1 = np.asarray(sim["V1"], float)
        level = ub["V_res"]
        below = np.flatnonzero(V1 <= level)
        detail.update(ub)
        if below.size == 0:
            out.append(Check(name, FAIL, None, "-", f"V1 never reached the ultimate level "
                             f"{level:.3g} m^2 (|y1| <= {ub['y1_max']:.3g} m)", detail))
        else:
            after = slice(int(below[0]), None)
            ymax = float(np.max(np.abs(y1[after])))
            v1max = float(np.max(V1[after]))
            detail.update(entry_time=float(t[below[0]]), max_abs_y1_after_entry=ymax)
            good = (v1max <= level * (1 + v.rtol) and ymax <= ub["y1_max"]
                    and ub.get("region_contains_bound", True))
            out.append(Check(name, BOUNDED if good else FAIL,
                             float((ub["y1_max"] - ymax) / ub["y1_max"]),
                             f"t>={t[below[0]]:.1f} s",
                             f"ultimately |y1| <= {ub['y1_max']:.3g} m for |V_c'| <= "
                             f"{spec.design.current_rate_max:g} m/s^2 (V1 <= {level:.3g} "
                             f"m^2 from t = {t[below[0]]:.0f} s); run: max |y1| {ymax:.3g} m",
                             detail))
    out.append(_check_estimate(law, sim, t, Vc, err, rate, speed, v.rtol, detail))
    if "V_T" in sim and "V_T_dot" in sim:  # the recorded certificate and its exact rate
        from dataclasses import replace

        from .lyapunov import check_derivative

        rec = {**sim, "V1": sim["V_T"], "V1dot": sim["V_T_dot"]}
        sat = np.asarray(sim["saturated"], bool)
        # Under thrust saturation the bias observer's error (tau - tau_cmd enters nu_dot,
        # not its model) moves with every change of the allocation's active set, which the
        # integrator steps across; beta_b W_b makes that visible in V_T. The saturated
        # stretches and 3 samples either side are left out (the rate is exact everywhere).
        skip = np.convolve(sat.astype(float), np.ones(7), mode="same") > 0
        c = check_derivative(rec, v.derivative_rtol, skip=skip)
        if skip.any():
            c = replace(c, summary=c.summary + f" (saturated stretches +-3 samples left out: "
                        f"{int(skip.sum())} samples)")
        out.append(replace(c, name="V_T_dot vs numerical derivative"))
    return out


def _check_truth(loop, law, spec, design, sim, ok, v, detail, name) -> Check:
    """Truth plant, constant current: the a posteriori residual bound of sec. 9.11."""
    t = np.asarray(sim["t"], float)
    y1 = np.asarray(sim["errors"])[:, 1]
    V1 = np.asarray(sim["V1"], float)
    ub = residual_bound(loop, law, spec, design, sim, ok, v)
    detail.update({k: val for k, val in ub.items() if k != "entry"})
    if ub.get("entry") is None:
        return Check(name, FAIL, None, "-", "not certified: truth plant, and no finite "
                     "residual level that the run enters (sec. 9.11)", detail)
    after = slice(ub["entry"], None)
    ymax = float(np.max(np.abs(y1[after])))
    v1max = float(np.max(V1[after]))
    detail.update(entry_time=float(t[ub["entry"]]), max_abs_y1_after_entry=ymax)
    good = v1max <= ub["V_res"] * (1 + v.rtol) and ymax <= ub["y1_max"]
    return Check(name, BOUNDED if good else FAIL, float((ub["y1_max"] - ymax) / ub["y1_max"]),
                 f"t>={t[ub['entry']]:.1f} s",
                 f"truth plant: ultimately |y1| <= {ub['y1_max']:.3g} m (residual force "
                 f"after the bias estimate |P^1/2 d| <= {ub['d_P']:.3g}, a posteriori from "
                 f"t = {ub['start_time']:.0f} s; V1 <= {ub['V_res']:.3g} m^2 from t = "
                 f"{t[ub['entry']]:.0f} s); run: max |y1| {ymax:.3g} m", detail)


def residual_bound(loop, law, spec, design, sim, ok, v, rounds: int = 6) -> dict:
    """Truth plant, constant current (sec. 9.11): the level ``V_res`` outside which
    ``V1_dot <= -b1 X^2 - lam Z^2 + c_X X + c_Z Z < 0``, with ``c_X = a_x V~u + a_q
    |Vu_dot|``, ``c_Z = a_z V~u + 2 mu d_P``; ``V~u = |V_c - Vu|``, ``|Vu_dot| <= k2 |q~|``
    and ``d_P = |P^1/2 (d - M^-1 S(M b_hat))|``, ``d = nu_dot_plant(tau) -
    nu_dot_model(tau_cmd)`` (:func:`pfctl.verify.lyapunov.mismatch_vectors`; the model
    error with the same force on both sides) minus the bias the law removes: the mismatch
    left after the bias estimate, which is what ``V1_dot`` sees (``tau_cmd = B_u u -
    S(M b_hat)``, sec. 9.11). All maxima
    over the samples from a start time on (a posteriori, like sec. 6.5's ``d_P``). For each
    start (0, 1/4, 1/2 of the run, the steady window's start) with every later sample
    usable, the region ``|y1| <= R`` is nested on the level (``R`` -> ``sqrt(2 V_res)``,
    maxima from the entry on); the smallest level the run enters is returned (``entry``:
    its first sample index, None if none)."""
    from .lyapunov import mismatch_vectors

    ctrl = loop.controller
    t = np.asarray(sim["t"], float)
    n = len(t)
    w, U = np.linalg.eigh(ctrl.P)
    Ph = U @ np.diag(w**0.5) @ U.T
    d = mismatch_vectors(spec, sim, design.p_range)
    if law.bias is not None and law.bias.enabled:
        ves = ctrl.vessel
        f_u = law.bias.saturate(np.asarray(sim["xc"], float)[:, 9:12] @ ves.M.T)
        d = d - f_u @ ves.Minv.T
    dP = np.linalg.norm(d @ Ph.T, axis=1)
    Vt = np.linalg.norm(np.asarray(sim["Vc"]) - np.asarray(sim["Vc_used"]), axis=1)
    Vd = law.observer.k2 * np.linalg.norm(np.asarray(sim["eta"])[:, :2]
                                          - np.asarray(sim["q_hat"]), axis=1)
    V1 = np.asarray(sim["V1"], float)
    err = np.asarray(sim["errors"])
    inside = (np.abs(err[:, 1]) <= spec.design.R_y) & (np.abs(err[:, 0]) <= spec.design.R_s)
    usable = ok & inside
    bad_after = np.cumsum(~usable[::-1])[::-1]  # unusable samples from i on
    kmax = current_mod.kappa_max(loop.path)
    cache: dict = {}

    def rc_of(R):
        if R not in cache:
            cache[R] = current_mod.region_constants(ctrl, law, R, spec.design.R_s, kmax,
                                                    v.samples, v.seed + 1)
        return cache[R]

    starts = sorted({int(np.searchsorted(t, x)) for x in
                     (0.0, t[-1] / 4, t[-1] / 2, max(t[-1] - 300.0, 0.0))})
    best: dict = {"entry": None, "start_time": None}
    for i0 in starts:
        if i0 >= n or bad_after[i0] > 0:
            continue
        R, start, levels = float(spec.design.R_y), i0, []
        for _ in range(rounds):
            rc = rc_of(R)
            sel = slice(start, None)
            cX = rc.a_x * Vt[sel].max() + rc.a_q * Vd[sel].max()
            cZ = rc.a_z * Vt[sel].max() + 2.0 * ctrl.mu * dP[sel].max()
            lev = current_mod.residual_level(rc, cX, cZ, ctrl.mu)
            below = np.flatnonzero(V1[start:] <= lev["V_res"])
            if lev["y1_max"] > R or below.size == 0:
                break
            levels.append(lev["y1_max"])
            cand = dict(lev, R_y=R, entry=start + int(below[0]), start_time=float(t[i0]),
                        d_P=float(dP[sel].max()), V_tilde_u_max=float(Vt[sel].max()))
            if best["entry"] is None or cand["y1_max"] < best["y1_max"]:
                best = dict(cand, nested_levels=list(levels))
            if lev["y1_max"] > 0.95 * R:
                break
            R, start = lev["y1_max"], cand["entry"]
    return best


def _check_estimate(law, sim, t, Vc, err, rate, speed, rtol, detail) -> Check:
    """The estimate against the observer's closed form (constant current) or its bound."""
    name = "current estimate"
    cross = {}
    tt = np.asarray(t)
    rel = err / np.maximum(speed, 1e-12)
    for lvl in (0.1, 0.01):
        above = np.flatnonzero(rel > lvl)
        cross[f"estimate_time_{lvl:g}"] = (0.0 if above.size == 0 else
                                           (float(tt[above[-1] + 1])
                                            if above[-1] + 1 < len(tt) else None))
    d = {**{k: detail[k] for k in ("estimate_final_error", "estimate_final_error_relative")},
         **cross}
    if rate == 0:
        ref = observer_closed_form(law.observer, tt, Vc[0])
        dev = float(np.max(np.linalg.norm(Vc - np.asarray(sim["Vc_hat"]) - ref, axis=-1)))
        tol = 1e-4 * max(float(speed.max()), 1e-3)
        d.update(max_deviation_from_closed_form=dev)
        return Check(name, PASS if dev <= tol else FAIL, float((tol - dev) / tol), "-",
                     f"V_c - V_hat = e^(A_o t) (0, V_c) to {dev:.2e} m/s (tolerance "
                     f"{tol:.1e}); final error {err[-1]:.2e} m/s", d)
    k1, k2 = law.observer.k1, law.observer.k2
    bound = k1 / k2 * rate
    tail = tt >= tt[-1] - min(300.0, tt[-1] / 2)
    mx = float(np.max(err[tail]))
    d.update(V_tilde_bound=bound, max_error_last=mx)
    return Check(name, BOUNDED if mx <= bound * (1 + 1e-6) + 1e-9 else FAIL,
                 float((bound - mx) / bound), "last samples",
                 f"|V_c - V_hat| <= {mx:.3g} m/s over the last {tt[-1] - tt[tail][0]:.0f} s "
                 f"(bound (k1/k2) rate = {bound:.3g}); final {err[-1]:.3g} m/s", d)


def ultimate_bound_nested(loop, law, spec, rate: float, v, rounds: int = 8) -> dict:
    """:func:`pfctl.current.ultimate_bound` with the region nested on itself (sec. 9.6):
    ``R_y`` replaced by the bound and the constants recomputed while it shrinks."""
    R = float(spec.design.R_y)
    kmax = current_mod.kappa_max(loop.path)
    best, levels = None, []
    for _ in range(rounds):
        rc = current_mod.region_constants(loop.controller, law, R, spec.design.R_s, kmax,
                                          v.samples, v.seed + 1)
        ub = current_mod.ultimate_bound(rc, law.observer, rate, loop.controller.mu)
        if ub["y1_max"] > R:
            break
        levels.append(ub["y1_max"])
        best = dict(ub, R_y=R)
        if ub["y1_max"] > 0.95 * R:
            break
        R = ub["y1_max"]
    if best is None:
        rc = current_mod.region_constants(loop.controller, law, float(spec.design.R_y),
                                          spec.design.R_s, kmax, v.samples, v.seed + 1)
        best = dict(current_mod.ultimate_bound(rc, law.observer, rate, loop.controller.mu),
                    R_y=float(spec.design.R_y), region_contains_bound=False)
    best["nested_levels"] = levels
    return best
