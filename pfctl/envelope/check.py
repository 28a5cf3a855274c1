"""The envelope's solver-free recheck, its block in verify.json, and the design for it.

:func:`recheck` samples the boundary and interior of ``S_c`` through the controller's own
command and the real allocation; :func:`verify_block` adds the run; :func:`tune_guidance`
picks the approach-angle length for the largest certified cross-track start. No I/O.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the current law's modules are imported where that law is handled
    from . import current_env
from .level import (
    LAW_REASON,
    SAT_RTOL,
    Envelope,
    _model,
    applied,
    compute,
    design_limits,
    recheck_verdict,
)
from .starts import state_from_errors
from .states import built, from_spec, not_covered, start_inside


# ------------------------------------------------------------------ solver-free recheck
def _ball(rng, n, dim, boundary):  # uniform on the unit sphere / in the unit ball
    x = rng.standard_normal((n, dim))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return x if boundary else x * rng.random((n, 1)) ** (1.0 / dim)


def recheck(env: Envelope, design, vessel, path, law, allocator=None, samples: int = 20000,
            seed: int = 0, level: float | None = None) -> dict:
    """Sample the boundary and interior of ``S_c`` (``c = level``, default the envelope's)
    and check, through the controller's own command and the real allocation:

    - ``thrust``: no sample saturated (``allocator.saturated``), and the sampled
      ``max |T^+ tau_cmd| / f_max`` below the certified bound (the bound is a bound);
    - ``invariance``: ``V1_dot < 0`` at every boundary sample (with the applied force);
    - ``decrease``: ``V1_dot <= 0`` inside (relative tolerance 1e-9);
    - ``speed_range``, ``region``, ``heading_wrap`` as in :func:`level_limits`.

    ``samples`` per kind (boundary, interior) and curvature. Returns ``ok``, ``checks``.
    """
    c = env.level if level is None else float(level)
    if not c > 0:
        raise ValueError("envelope recheck: the level is 0 (nothing is certified)")
    m = _model(design, vessel, law, allocator)
    ctrl, mu = m.ctrl, m.ctrl.mu
    rng = np.random.default_rng(seed)
    w, U = np.linalg.eigh(design.P)
    Pmh = U @ np.diag(w**-0.5) @ U.T
    res: dict[str, Any] = dict(
        level=c, samples=0, saturated=0, thrust_max=0.0,
        thrust_bound=float(env.thrust_bound.max()), boundary_V1dot_max=-np.inf,
        interior_V1dot_max=-np.inf, u_outside=0, region_outside=0, wrapped=0,
        errors_mismatch=0.0)
    rel = []
    for kappa in sorted(set(env.curvatures)):
        segs = np.flatnonzero(np.isclose(path.k, kappa))
        for boundary in (True, False):
            zeta = _ball(rng, samples, 6, boundary)
            j = rng.choice(segs, samples)
            s = path.s0[j] + path.seg_len[j] * (0.02 + 0.96 * rng.random(samples))
            r = np.sqrt(2 * c)
            s1, y1, e = r * zeta[:, 0], r * zeta[:, 1], np.sqrt(law.gamma) * r * zeta[:, 2]
            z = np.sqrt(c / mu) * zeta[:, 3:] @ Pmh.T
            eta, nu = state_from_errors(law, path, s, s1, y1, e, z)
            sig = ctrl.command(eta, nu, s, path)
            res["errors_mismatch"] = max(res["errors_mismatch"], float(np.max(np.abs(
                np.stack([sig["s1"] - s1, sig["y1"] - y1,
                          sig["psi_f"] - (e + law.delta(y1))])))))
            tau_cmd = sig["tau_cmd"]
            frac = np.max(np.abs(tau_cmd @ m.T_pinv.T) / m.f_max, axis=1)
            sat, nu_dot = applied(vessel, allocator, tau_cmd, nu)
            x_dot = law.kinematics(sig["s1"], sig["y1"], sig["psi_f"], sig["kappa"],
                                   sig["s_dot"], nu)
            V1dot = ctrl.V1_rate(sig, x_dot, nu_dot, sig["s_dot"])
            V1 = ctrl.V1(sig["s1"], sig["y1"], sig["psi_f"], sig["z"])
            rel.append(float(np.max(np.abs(V1 - c * np.sum(zeta**2, axis=1)))) / c)
            key = "boundary_V1dot_max" if boundary else "interior_V1dot_max"
            scale = np.abs(V1dot).max() + 1e-300
            res[key] = max(res[key], float(np.max(V1dot / scale)))
            res["samples"] += samples
            res["saturated"] += int(sat.sum())
            if frac.max() > res["thrust_max"]:
                i = int(np.argmax(frac))
                res["thrust_max"] = float(frac.max())
                res["worst"] = dict(s1=float(s1[i]), y1=float(y1[i]), heading_error=float(e[i]),
                                    z=z[i].tolist(), kappa=float(kappa),
                                    thruster=int(np.argmax(np.abs(tau_cmd[i] @ m.T_pinv.T)
                                                           / m.f_max)))
            res["u_outside"] += int(np.sum((nu[:, 0] < ctrl.p_min) | (nu[:, 0] > ctrl.p_max)))
            res["region_outside"] += int(np.sum((np.abs(y1) > m.R_y) | (np.abs(s1) > m.R_s)))
            res["wrapped"] += int(np.sum(np.abs(e + law.delta(y1)) >= np.pi))
    res["V1_relative_error"] = max(rel)
    return recheck_verdict(res, c, "V1")


# ------------------------------------------------------------------ design for the envelope
def tune_guidance(design, spec, decay_rate: float, eps_values, gamma_values=(None,),
                  n: int = 41):
    """Design for the envelope: the approach-angle length ``eps`` (and heading weight
    ``gamma``) with the largest certified per-axis ``y1_max`` among those whose near-path
    cross-track decay rate ``theta_a V_d / eps`` [1/s] is at least ``decay_rate``.

    The kinematic gains enter neither C.2 nor (unless ``design.kz`` is ``c3``) ``Kz``: the
    design is reused. Returns ``(best, rows)``; ``best`` None if no candidate qualifies.
    """
    if design.attrs.get("kz_mode") == "c3":
        raise ValueError("tune_guidance: design.kz mode c3 makes Kz depend on the kinematic "
                         "gains (C.1 constants); redesign per candidate instead")
    g0 = spec.guidance
    Vd = float(np.hypot(g0.u_d, g0.v_d))
    rows = []
    for eps in eps_values:
        for gamma in gamma_values:
            upd = {"eps": float(eps)} | ({} if gamma is None else {"gamma": float(gamma)})
            g = g0.model_copy(update=upd)
            rate = g.theta_a * Vd / g.eps
            row = dict(eps=g.eps, gamma=g.gamma, decay_rate=rate, meets=rate >= decay_rate)
            if row["meets"]:
                env = from_spec(design, spec.model_copy(update={"guidance": g}), n)
                row.update(level=env.level, y1_max=env.per_axis["y1_max"],
                           y1_box=env.box["y1_max"], binding=env.binding)
            rows.append(row)
    ok = [r for r in rows if r["meets"]]
    return (max(ok, key=lambda r: r["y1_max"]) if ok else None), rows


# ------------------------------------------------------------------ for verify
CURRENT_LAW = "feedforward_current"
_MEMO: dict = {}
"""Envelopes already computed in this process, by :func:`_memo_key` (a sweep verifies
many runs of one design: the level does not depend on the start)."""


_RECHECKS: dict = {}
"""Rechecks already run in this process, by envelope (held, so its id stays its own),
samples and seed."""


_GRID_MEMO: dict = {}
"""The current law's grid bounds by :func:`_memo_key` and ``(level, grid)``: the level
the search (a sweep's design task, or verify's own) ends at is the one verify then
evaluates (same process)."""


def _memo_key(design, spec, n: int) -> str:
    """What the envelope depends on: the design's matrices and scalars, and the spec's
    vessel, path, guidance and allocation."""
    import hashlib
    import json

    h = hashlib.sha256()
    for a in (design.P, design.W, design.Kz_law, design.vertices):
        h.update(np.ascontiguousarray(np.asarray(a, float)).tobytes())
    keys = [design.attrs.get(k) for k in ("mu", "R_y", "R_s")] + list(design.p_range)
    dump = spec.model_dump(mode="json")
    law = dump["simulation"]["law"]
    cur = ([dump["design"].get(k) for k in ("current_max", "observer", "bias_observer", "R_y",
                                            "R_s")]
           if law == CURRENT_LAW else [])
    h.update(json.dumps([keys, n, dump["vessel"], dump["path"], dump["guidance"],
                         dump["simulation"]["allocation"], law, cur], sort_keys=True,
                        default=str).encode())
    return h.hexdigest()


def stored_limits(design, n: int) -> dict | None:
    """The level limits a design carries for grid ``n`` (or None): a sweep's design task
    attaches them (:func:`design_attrs`), design.h5 files of earlier versions hold them;
    ``pfctl design`` no longer stores them (verify searches, docs/theory.md sec. 6.10.10)."""
    import json

    a = design.attrs
    lim = a.get("envelope_limits")
    if a.get("envelope_grid") != n or not isinstance(lim, (str, dict)):
        return None
    return json.loads(lim) if isinstance(lim, str) else dict(lim)


def design_attrs(design, spec) -> dict:
    """The level limits of ``design`` (``verify.envelope`` on and the law covered) and the
    grid they were found on, as attributes a design can carry: a sweep's design task
    attaches them once per design, so that verify in every worker evaluates the bound at
    the level only instead of searching (:func:`stored_limits`). The search with
    :func:`~.level.quick_proof` (:func:`~.level.design_limits`)."""
    import json

    if not spec.verify.envelope or LAW_REASON in not_covered(spec):
        return {}
    n = spec.verify.envelope_grid
    if spec.simulation.law == CURRENT_LAW:  # its search shares grids with verify's
        lim = envelope_of(design, spec, n=n, use_stored=False).limits
    else:  # the limits only: no box, no start check (verify builds those)
        lim = design_limits(design, *built(spec), n=n)
    return dict(envelope_limits=json.dumps(lim), envelope_grid=n)


def envelope_of(design, spec, built_model=None, n: int | None = None,
                use_stored: bool = True) -> Envelope | current_env.CurrentEnvelope:
    """:func:`compute` for a spec (grid ``verify.envelope_grid``), from the limits stored
    in design.h5 if there are any (``use_stored``), remembered per process."""
    n = n or spec.verify.envelope_grid
    lim = stored_limits(design, n) if use_stored else None
    base = _memo_key(design, spec, n)
    key = base + repr(sorted((lim or {}).items()))
    if key not in _MEMO:
        if len(_MEMO) > 64:
            _MEMO.clear()
            _GRID_MEMO.clear()
        ves, path, law, alloc = built_model or built(spec)
        if spec.simulation.law == CURRENT_LAW:  # design's search and verify share grids
            from . import current_env

            _MEMO[key] = current_env.compute(design, spec, ves, path, law, alloc,
                                             current_grid(n), limits=lim,
                                             memo=_GRID_MEMO.setdefault(base, {}))
        else:
            _MEMO[key] = compute(design, ves, path, law, alloc, n, limits=lim)
    return _MEMO[key]


def envelope_key(design, spec) -> str:
    """The key :func:`envelope_of` (stored limits, grid ``verify.envelope_grid``)
    remembers the envelope of ``design`` and ``spec`` by: what it depends on."""
    n = spec.verify.envelope_grid
    return _memo_key(design, spec, n) + repr(sorted((stored_limits(design, n) or {}).items()))


def remember(design, spec, key: str, env) -> bool:
    """Adopt ``env``, which :func:`envelope_of` gave for ``key`` (:func:`envelope_key`) in
    another process, as this process's envelope of ``design`` and ``spec`` if ``key`` is
    theirs (a sweep's level search computes it once for every worker). True when this
    process now holds an envelope for them (one already held is kept)."""
    if key != envelope_key(design, spec):
        return False
    if key not in _MEMO:
        if len(_MEMO) > 64:
            _MEMO.clear()
            _GRID_MEMO.clear()
        _MEMO[key] = env
    return True


def current_grid(n: int) -> int:
    """Nodes per ``xi`` axis for the current law (five cell axes instead of three): half
    of ``verify.envelope_grid``'s steps (41 -> 21)."""
    return max(11, (n - 1) // 2 + 1)


def verify_block(design, spec, sim: dict | None = None,
                 env: Envelope | current_env.CurrentEnvelope | None = None,
                 samples: int | None = None, s_start: float | None = None
                 ) -> tuple[dict, str, str]:
    """The ``envelope`` block of verify.json, a status (``pass``/``fail``) and a summary.

    ``s_start``: the target's arc length at the start when it is known to be the closest
    path point (an in-memory run's ``s[0]``, which the simulation set by the same search);
    None: searched here.

    ``fail``: the solver-free recheck fails, or from the first sample inside the envelope
    (``run.enters_envelope_at``; t = 0 for a start inside) the run shows a saturated
    sample, a thrust at a limit or a rise of ``V1``. A start outside (or a spec not covered,
    ``not_covered``) is reported (``start_inside`` false), not failed.
    """
    reasons = not_covered(spec)
    if LAW_REASON in reasons:
        keys = ("y1_max", "s1_max", "heading_error_max", "velocity_error_max")
        return (dict({k: None for k in keys}, start_inside=False, not_covered=reasons),
                "pass", "not applicable: " + reasons[0])
    ves, path, law, alloc = bm = built(spec)
    if not np.all(np.linalg.eigvalsh(0.5 * (design.P + design.P.T)) > 0):
        keys = ("y1_max", "s1_max", "heading_error_max", "velocity_error_max")
        return (dict({k: None for k in keys}, start_inside=False, not_covered=reasons),
                "fail", "P is not positive definite: V1 has no bounded level set")
    env = env or envelope_of(design, spec, bm)
    from . import current_check, current_env

    is_current = isinstance(env, current_env.CurrentEnvelope)
    if not env.level > 0:
        return (dict(env.to_dict(), start_inside=False, not_covered=reasons), "fail",
                f"no level is certified ({env.binding})")
    if not env.thrust_bound.max() < 1 - SAT_RTOL:  # e.g. a stored level the grid refutes
        return (dict(env.to_dict(), start_inside=False, not_covered=reasons), "fail",
                f"level {env.level:.4g} m^2 is not certified: thrust bound "
                f"{env.thrust_bound.max():.4f} of a limit on the grid")
    n = samples or spec.verify.envelope_samples
    rkey = (id(env), n, spec.verify.seed)
    if _RECHECKS.get(rkey, (None,))[0] is not env:  # the recheck does not depend on the start
        if len(_RECHECKS) > 64:
            _RECHECKS.clear()
        if isinstance(env, current_env.CurrentEnvelope):
            res = current_check.recheck(env, design, ves, path, law, alloc, samples=n,
                                        seed=spec.verify.seed)
        else:
            res = recheck(env, design, ves, path, law, alloc, samples=n, seed=spec.verify.seed)
        _RECHECKS[rkey] = (env, res)
    rc = _RECHECKS[rkey][1]
    i0 = spec.simulation.initial
    eta0, nu0 = [i0.x, i0.y, i0.psi], [i0.u, i0.v, i0.r]
    if isinstance(env, current_env.CurrentEnvelope):  # V_T of the start as simulated
        # (q_hat = q, V_hat = 0)
        cur = spec.simulation.plant.current
        V_c = cur.speed * np.array([np.cos(cur.direction), np.sin(cur.direction)])
        start_V_T = current_env.start_V_T(env, path, eta0, nu0, V_c)
        inside = start_V_T <= env.level
    else:
        inside = start_inside(env, path, eta0, nu0, s_start)
    if is_current:
        extra = dict(start_V_T=start_V_T)
    else:
        extra = {}
    block = dict(env.to_dict(), **extra, start_inside=bool(inside and not reasons),
                 not_covered=reasons,
                 recheck=dict(ok=rc["ok"], checks=rc["checks"], samples=rc["samples"],
                              saturated=rc["saturated"], thrust_max=rc["thrust_max"]))
    status, problems = "pass", []
    if not rc["ok"]:
        status = "fail"
        problems.append("recheck failed: " + ", ".join(k for k, v in rc["checks"].items()
                                                       if not v))
    V1 = np.zeros(0)  # V1, or V_T for the current law, along the run
    if sim is not None and not reasons:
        V1 = (current_check.run_V_T(env, sim) if isinstance(env, current_env.CurrentEnvelope)
              else np.asarray(sim["V1"]))
    entry = np.flatnonzero(V1 <= env.level)  # from here on the run is certified
    if entry.size:
        i = int(entry[0])
        thr = np.asarray(sim.get("thrust", np.zeros((0, 0))))[i:]
        f_max = alloc.thrusters.f_max if alloc is not None else None
        peak = float(np.max(np.abs(thr) / f_max)) if thr.size and f_max is not None else None
        over = bool(peak is not None and peak >= 1.0)
        n_sat = int(np.sum(np.asarray(sim["saturated"])[i:]))
        rise = float(np.max(np.diff(V1[i:]), initial=0.0))
        block["run"] = dict(enters_envelope_at=float(sim["t"][i]), start_V1=float(V1[0]),
                            saturated_samples=n_sat, thrust_over_limit=over,
                            thrust_peak_fraction=peak, V1_max_rise=rise)
        # V_T's observer terms carry the integrator's error times beta: the current law's
        # rise is judged with verify.rtol (as verify's V_T check), V1's with 1e-9
        tol = spec.verify.rtol if is_current else 1e-9
        if n_sat or over or rise > tol * max(float(V1[i]), 1e-300):
            status = "fail"
            problems.append(f"inside the envelope from t = {float(sim['t'][i]):.1f} s but "
                            f"{n_sat} saturated samples, thrust at a limit {over}, "
                            f"V1 rise {rise:.3g} m^2")
    if V1.size and block["start_inside"] != bool(V1[0] <= env.level):
        status = "fail"
        problems.append(f"the run's {'V_T' if is_current else 'V1'}(0) = "
                        f"{float(V1[0]):.6g} m^2 and the spec's start "
                        f"(inside: {block['start_inside']}) disagree about the level")
    where = "inside" if block["start_inside"] else "outside (not certified)" + (
        f", enters at t = {block['run']['enters_envelope_at']:.1f} s" if "run" in block else "")
    summary = (f"{env.binding}-limited level {env.level:.4g} m^2: box |y1| <= "
               f"{env.box['y1_max']:.3g} m, |e| <= {env.box['heading_error_max']:.3g} rad; "
               f"start {where}" + ("; " + "; ".join(problems) if problems else ""))
    return block, status, summary
