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

``d`` is measured per sample as ``nu_dot_plant(tau) - nu_dot_model(tau_cmd)``
(:func:`mismatch_vectors`): model error, clipping of ``p`` and thruster lag. Beside the sound
level, :func:`linear_ultimate_bound` gives a first-order bound (peak-to-peak gains of the
loop linearized at the path, fed with the tail's ``d`` and the current), tight to a factor
1-3 where ``sqrt(2 V_res)`` is 8-250 times the observed value (docs/theory.md sec. 6.5a).
A thruster lag is certified only locally, near the path (:mod:`pfctl.verify.lag`).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .checks import BOUNDED, FAIL, PASS, Check
from .linear_bound import (  # noqa: F401 (re-exported: the first-order bound moved)
    TAIL_FRACTION,
    error_jacobian,
    linear_ultimate_bound,
    peak_gains,
)


@functools.lru_cache(maxsize=4)
def _rays(n: int):
    """``cos, sin`` of ``n`` ray angles evenly spaced on ``[0, pi/2]``, the angles, and
    the products ``cos sin, cos^2, sin^2``."""
    th = np.linspace(0.0, np.pi / 2, n)
    c, s = np.cos(th), np.sin(th)
    out = (c, s, th, c * s, c * c, s * s)
    for a in out:
        a.flags.writeable = False
    return out


@functools.lru_cache(maxsize=4)
def _rays_every(n: int, step: int):
    """Every ``step``-th ray of :func:`_rays` (contiguous copies): ``c, s, cs, c2, s2``."""
    c, s, _, cs, c2, s2 = _rays(n)
    out = tuple(np.ascontiguousarray(a[::step]) for a in (c, s, cs, c2, s2))
    for a in out:
        a.flags.writeable = False
    return out


@functools.lru_cache(maxsize=4)
def _unit(points: int) -> np.ndarray:
    u = np.linspace(0.0, 1.0, points)
    u.flags.writeable = False
    return u


def _compiled() -> bool:
    from .residual_jit import active

    return active()


def residual_level(b1, lam, a1, a0, c1, cx, cz, n=20001, stages: int = 7,
                   points: int = 33, coarse: int = 10) -> float:
    """Largest ``V1 = cx X^2 + cz Z^2`` where ``-b1 X^2 - lam Z^2 + a1 X Z + a0 Z + c1 X >= 0``
    (``X, Z >= 0``); inf when the quadratic part is not negative definite.

    Rays are cast in the rescaled plane ``(sqrt(b1) X, sqrt(lam) Z)``, where the quadratic
    part is round; the bracket of the best ray (its two neighbours) is then refined by
    ``stages`` vectorized grids of ``points`` angles, each around the best angle of the
    previous one (a factor ``(points - 1) / 2 = 16`` per stage: ``1.6e-4 / 16^7 = 6e-13``
    rad after 7), so that a peak between rays (``b1 << lam``) is not missed. The same level
    as the golden section it replaced, to round-off (tests/test_residual_level.py).

    The best of the ``n`` rays is found on every ``coarse``-th ray first, then among the
    ``2 coarse + 1`` rays around that one: the same ray as a scan of all ``n`` unless two
    separate peaks are within the coarse grid's error of each other (not met on the
    tested cases; ``coarse=1`` scans every ray).

    Where numba is loaded (the sweep's workers) the same search runs compiled
    (:mod:`.residual_jit`: the same level to the last bit, without numpy's per-call
    overhead).
    """
    if b1 <= 0 or lam <= 0 or a1 >= 2 * np.sqrt(b1 * lam):
        return float("inf")
    b1, lam, a1, a0, c1, cx, cz = map(float, (b1, lam, a1, a0, c1, cx, cz))
    sb, sl = math.sqrt(b1), math.sqrt(lam)
    k_cs, k_s, k_c, k_x, k_z = a1 / (sb * sl), a0 / sl, c1 / sb, cx / b1, cz / lam

    def levels(c, s, cs, c2, s2):  # the level on the rays of cos c, sin s
        rho = np.maximum(k_s * s + k_c * c, 0.0) / (1.0 - k_cs * cs)
        return rho * rho * (k_x * c2 + k_z * s2)

    c, s, th, cs, c2, s2 = _rays(n)
    if _compiled() and all(map(math.isfinite, (k_cs, k_s, k_c, k_x, k_z))):
        from .residual_jit import search

        return float(search(k_cs, k_s, k_c, k_x, k_z, c, s, th, cs, c2, s2, coarse, stages,
                            _unit(points)))
    if coarse > 1 and (n - 1) % coarse == 0:
        jc = coarse * int(np.argmax(levels(*_rays_every(n, coarse))))
        i0, i1 = max(jc - coarse, 0), min(jc + coarse, n - 1) + 1
        win = levels(c[i0:i1], s[i0:i1], cs[i0:i1], c2[i0:i1], s2[i0:i1])
        j = i0 + int(np.argmax(win))
        best = float(win[j - i0])
    else:
        vals = levels(c, s, cs, c2, s2)
        j = int(np.argmax(vals))
        best = float(vals[j])
    lo, hi = float(th[max(j - 1, 0)]), float(th[min(j + 1, n - 1)])
    u = _unit(points)
    for _ in range(stages):
        g = lo + (hi - lo) * u
        cg, sg = np.cos(g), np.sin(g)
        v = levels(cg, sg, cg * sg, cg * cg, sg * sg)
        k = int(np.argmax(v))
        best = max(best, float(v[k]))
        lo, hi = float(g[max(k - 1, 0)]), float(g[min(k + 1, points - 1)])
    return best


def mismatch_samples(spec, sim: dict, P: np.ndarray, p_range, d=None) -> np.ndarray:
    """``|P^1/2 d|`` at every sample [1/s], ``d`` from :func:`mismatch_vectors` (or the
    given ``d`` (n, 3), so that it is computed once)."""
    w, U = np.linalg.eigh(P)
    Ph = U @ np.diag(np.sqrt(w)) @ U.T
    d = mismatch_vectors(spec, sim, p_range) if d is None else d
    return np.linalg.norm(d @ Ph.T, axis=1)


def mismatch_vectors(spec, sim: dict, p_range, vessel=None) -> np.ndarray:
    """``d = nu_dot_plant(tau) - nu_dot_model(tau_cmd)`` at every sample (n, 3)
    [m/s^2, m/s^2, rad/s^2].

    The model is the controller's, ``M nu' + D(p) nu = tau_cmd`` with ``p`` the measured
    surge speed clipped to ``p_range`` (what the certificate assumes); the plant is the one
    simulated (truth plant with its scale errors, or the nominal model at the true ``u``)
    driven by the force the actuators actually delivered. So ``d`` holds the model error
    (for the truth plant at nominal scales only the surge row ``-(M22 v + M23 r) r / M11``
    and the clipping error, docs/theory.md sec. 6.5) and the thruster lag
    ``M^-1 (tau - tau_cmd)`` (sec. 6.9). Zero for the nominal plant with ideal actuators.
    ``vessel``: the controller's vessel of ``spec.vessel`` if already built (the same
    immutable object ``vessel.from_spec`` returns).
    """
    from .. import vessel as vessel_mod

    ves = vessel_mod.from_spec(spec.vessel) if vessel is None else vessel
    plant = spec.simulation.plant
    nu, tau = np.asarray(sim["nu"], float), np.asarray(sim["tau"], float)
    tau_cmd = np.asarray(sim.get("tau_cmd", tau), float)
    if plant.model == "truth":
        tr = vessel_mod.truth_plant(ves, plant.M_scale, plant.D_scale, np.zeros(2), q=plant.q)
        cor = tr.coriolis(nu)  # elementwise over the rows: no loop over samples
        a_true = (tau - cor - nu @ tr.D.T) @ tr.Minv.T
    else:
        Du = ves.D(nu[:, 0])
        a_true = (tau - np.einsum("nij,nj->ni", Du, nu)) @ ves.Minv.T
    Dp = ves.D(np.clip(nu[:, 0], *p_range))
    a_model = (tau_cmd - np.einsum("nij,nj->ni", Dp, nu)) @ ves.Minv.T
    return a_true - a_model


MAX_EXCLUDED = 0.5
"""A run of which more than this fraction of the samples lies outside the certificate
(saturated, or the surge speed outside the design range) cannot pass (D15)."""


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
    lag = bool(sim_attrs.get("thrust_lag", False))
    certified = (s_sim.law == "feedforward" and s_sim.plant.model == "nominal" and cur == 0
                 and not lag)
    # Truth plant at nominal parameters, no current, on a path without curvature: the
    # remainder C(nu) nu - p D1 nu = [-(M22 v + M23 r) r, 0, 0] vanishes on the path
    # (r_d = 0 there), so the theory allows convergence (sec. 6.5): checked like the
    # certified case, on the exact V1dot.
    pl = s_sim.plant
    kap = sim.get("kappa")
    straight = kap is not None and bool(np.all(np.abs(np.asarray(kap)) < 1e-12))
    nominal_truth = (s_sim.law == "feedforward" and pl.model == "truth" and cur == 0
                     and not lag and straight and np.allclose(pl.M_scale, 1.0)
                     and np.allclose(pl.D_scale, 1.0) and pl.q is None)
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
    n_out = len(t) - int(ok.sum())
    sat_info["excluded_samples"] = n_out
    if n_out > MAX_EXCLUDED * len(t):
        return Check(name, FAIL, None, "whole run", f"{n_out} of {len(t)} samples excluded "
                     f"({n_sat} saturated, {int(outside.sum())} outside the speed range): "
                     f"the certificate covers less than {1 - MAX_EXCLUDED:.0%} of the run",
                     sat_info)
    scale = float(np.max(np.abs(V1dot[ok]))) + 1e-300
    tol = spec.verify.rtol * scale
    at = design.attrs
    if certified or (nominal_truth and np.all(V1dot[ok] <= tol)):
        viol = V1dot[ok] - tol
        j = int(np.argmax(viol))
        tj = float(t[ok][j])
        passed = viol[j] <= 0
        note = ("truth plant at nominal parameters on a straight path (the remainder "
                "vanishes on the path): " if nominal_truth else "")
        return Check(name, PASS if passed else FAIL, float(-V1dot[ok][j] / scale),
                     f"t={tj:.1f} s",
                     note + f"V1dot <= {spec.verify.rtol:g} max|V1dot| at {int(ok.sum())} "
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
    dP_run = np.asarray(sim_attrs.get("model_mismatch", np.zeros(len(t))), float)
    if dP_run.shape != t.shape:
        dP_run = np.full(len(t), float(sim_attrs.get("model_mismatch_max", 0.0)))
    # Saturated samples are outside the certificate (force error of another kind); samples
    # with u outside the design range stay in: their clipping error (u - p) D1 nu is in d.
    dP_run = np.where(~sat, dP_run, 0.0)
    dP = float(dP_run.max())
    # The controller's phi_dot ignores the current: the true one differs by the derivative
    # of r_d along the current seen in the path frame (largest on the run).
    dphi = float(sim_attrs.get("current_phi_dot_max", 0.0))
    a0_phi = 2 * mu * float(np.linalg.norm(Ph[:, 2])) * dphi
    c1 = cur * np.sqrt(2 + at["ddelta_max"] ** 2 / g.gamma)
    Vd = float(np.hypot(g.u_d, g.v_d))

    def vres(R, d):
        b1w = min(g.K1, g.K2, g.theta_a * Vd / (R + g.eps))
        return residual_level(b1w, lam, a1, a0 + 2 * mu * d + a0_phi, c1, 0.5, mu)

    # Nested levels (sec. 6.5): level k holds on |y1| <= R_k with the mismatch d_k. Once
    # the run is inside {V1 <= level k} it stays there, so the next level may use the
    # mismatch measured from that entry on (a posteriori along the run, like d itself).
    regions, dks, entry = [float(at["R_y"])], [dP], [0]
    levels = [vres(regions[0], dP)]
    while np.isfinite(levels[-1]) and len(regions) < 60:
        R_next = float(np.sqrt(2 * levels[-1]))
        inside_set = np.flatnonzero(V1 <= levels[-1])
        if not inside_set.size:
            break
        i0 = int(inside_set[0])
        d_next = float(dP_run[i0:].max())
        L_next = vres(min(R_next, regions[-1]), d_next)
        if L_next >= levels[-1] * (1 - 1e-3):
            break
        regions.append(min(R_next, regions[-1]))
        dks.append(d_next)
        entry.append(i0)
        levels.append(L_next)
    Vres = levels[-1]
    a0 = a0 + 2 * mu * dP + a0_phi
    lin = {}
    if s_sim.law == "feedforward" and "d_vectors" in sim_attrs:
        lin = linear_ultimate_bound(spec, design, sim, np.asarray(sim_attrs["d_vectors"]),
                                    ~sat)
    detail = {"V_res": Vres, "y1_ultimate_bound": float(np.sqrt(2 * Vres)),
              "lambda_Q": lam, "a1": a1, "a0": a0, "c1": c1, "model_mismatch_max": dP,
              "model_mismatch_per_level": dks, "level_entry_times": [float(t[i]) for i in entry],
              "current_phi_dot_max": dphi, "thrust_lag": lag, **lin,
              "regions": regions, "levels": levels, **sat_info}
    if not np.isfinite(levels[0]):
        return Check(name, FAIL, None, "-", "no residual level: the bound on V1dot is not "
                     f"negative at large errors (lambda_Q = {lam:.3g})", detail)
    ay = np.abs(sim["errors"][:, 1])
    inside = ay <= regions[0]
    # Each sample against the level of the smallest region that contains it and whose
    # mismatch bound applies to it (from that level's entry time on).
    R, E = np.asarray(regions), np.asarray(entry)
    idx = np.arange(len(t))
    # (levels x samples) table of "level k applies", then the last level that applies
    applies = (R[:, None] >= ay[None, :]) & (E[:, None] <= idx[None, :])
    last = len(R) - 1 - np.argmax(applies[::-1], axis=0)
    k = np.where(ay <= R[0], last, 0)
    threshold = np.asarray(levels)[k]
    above = ok & inside & (V1 > threshold)
    detail["outside_region_samples"] = int((~inside).sum())
    bound_txt = (f"ultimate |y1| <= {np.sqrt(2 * Vres):.3g} m (V_res = {Vres:.3g} m^2, "
                 f"{len(regions)} nested regions)"
                 + (f"; first order: |y1| <= {lin['y1_linear_bound']:.3g} m"
                    if "y1_linear_bound" in lin else "")
                 + (f"; a posteriori on the tail: max |y1| <= {lin['y1_tail_bound']:.3g} m "
                    f"(observed {lin['tail_abs_y1']:.3g} m)" if "y1_tail_bound" in lin else "")
                 + ("; thruster lag: V1 is not a Lyapunov function of the lagged loop, its "
                    "force error M^-1 (tau - tau_cmd) is in d, measured on the run (local "
                    "certificate: 'thruster lag certificate')" if lag else ""))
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


KINK_WINDOW_STEPS = 2.0
"""Samples within this many integrator steps of a kink of the right-hand side are not
compared (the step across a kink, and its interpolated samples, are not smooth)."""
KINK_WINDOW_MAX = 5.0
"""Longest such window [s] (the mean step comes from the file: it may not hide more)."""
LOCAL_WINDOW = 2.5
"""Half-width [s] of the window that sets the local size of ``V1dot`` (at least 5 samples)."""


def mean_step(sim_attrs: dict | None) -> float:
    """The integrator's mean step on the run [s] from its statistics (6 evaluations per
    Dormand-Prince step; fewer for LSODA, so the estimate is long there); 0 if unknown."""
    a = sim_attrs or {}
    try:
        nfev, t_end = float(a["integrator_nfev"]), float(a["integrator_t_end"])
    except (KeyError, TypeError, ValueError):
        return 0.0
    if not (np.isfinite(nfev) and np.isfinite(t_end)) or nfev < 6 or t_end <= 0:
        return 0.0
    return t_end / (nfev / 6.0)


def check_derivative(sim: dict, rtol: float, sim_attrs: dict | None = None,
                     skip: np.ndarray | None = None) -> Check:
    """Recorded ``V1dot`` against the recorded ``V1``: over every pair of sample intervals,
    ``V1(t_k+1) - V1(t_k-1)`` against Simpson's rule on ``V1dot`` (docs/theory.md sec. 6.6).

    The integral form of a numerical derivative: Simpson's error is ``h^5/90 |d5 V1|``,
    where a central difference errs by ``h^2/6 |d3 V1|``, which at 2 Hz is a few per cent
    wherever ``V1dot`` turns within seconds (bounded runs with a current). ``skip``: samples
    the caller leaves out (boolean, one per sample).
    """
    name = "V1dot vs numerical derivative"
    t, V1, V1dot = sim["t"], sim["V1"], sim["V1dot"]
    if not (np.all(np.isfinite(V1)) and np.all(np.isfinite(V1dot))):
        return Check(name, FAIL, None, "-", "no Lyapunov function recorded (no certificate "
                     "to check)", {})
    if len(t) < 5:
        return Check(name, FAIL, None, "-", f"too few samples ({len(t)}) to differentiate",
                     {})
    # psi_f is the continuous lift (docs/theory.md sec. 3.5): V1 has no wrap to skip.
    sat = sim["saturated"].astype(bool)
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
    # The integrator steps across a kink (it does not stop there) and the samples inside
    # that step are interpolated across it: their V1 is off by the step's kink error, which
    # at a high output rate falls on a few short intervals (D14). Those samples are left
    # out over the step's length, not over a number of samples.
    w = min(KINK_WINDOW_STEPS * mean_step(sim_attrs), KINK_WINDOW_MAX)
    if w > 0 and kj.any():
        tk = t[np.flatnonzero(kj)]
        lo = np.searchsorted(tk, t - w, side="left")
        hi = np.searchsorted(tk, t + w, side="right")
        edge |= hi > lo
    use = ~edge
    if skip is not None:
        use &= ~np.asarray(skip, bool)
    use[[0, -1]] = False
    # Relative to the local size of V1dot (a window of +-2.5 s, >= 5 samples), so that a zero
    # crossing of V1dot does not count as a large relative error.
    ref = float(np.max(np.abs(V1dot[use]))) if use.any() else 1.0
    dt = float(np.median(np.diff(t)))
    half = max(5, int(round(LOCAL_WINDOW / dt))) if dt > 0 else 5
    pad = np.pad(np.abs(V1dot), half, mode="edge")
    local = np.max(np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1), axis=1)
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
