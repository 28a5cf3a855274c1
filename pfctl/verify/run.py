"""Verify a run: every check a design (and its simulation) supports, no solver called.

One check, one line in :func:`verify_run`: each check is a function of the spec, the
design and (for the trajectory checks) the signals recomputed from the run's raw state
(:func:`.recompute.recompute_signals`), never of the numbers a file claims.
"""

from __future__ import annotations

import numpy as np

from ..build import build
from ..closedloop import IX_S
from ..guidance import KinematicLaw
from .checks import PASS, Check, Status
from .design_spec import check_design_spec
from .kinematic import check_c1, check_identity
from .lag import check_thruster_lag
from .lmi_grid import check_c2, check_c3, check_descriptor, parameter_grid
from .lyapunov import (
    KINK_WINDOW_MAX,
    KINK_WINDOW_STEPS,
    _curvature_jumps,
    check_derivative,
    check_trajectory,
    mean_step,
    mismatch_samples,
    mismatch_vectors,
)
from .performance import performance
from .recompute import (
    SOLUTION_FACTOR,
    check_replay,
    check_solution,
    check_start,
    checked_states,
    kinks,
    recompute_signals,
    replay_sampled,
    state_rows,
    y1_rate,
)
from .sampling import check_derivative_sampled, check_sampling


def heading_branch(sim: dict) -> float | None:
    """The run's heading branch ``k0`` as ``sim.h5`` records it (``/sim/xc[:, 1]``,
    docs/theory.md sec. 3.5); None for a file without it (its ``psi_f`` was wrapped)."""
    xc = sim.get("xc")
    if xc is None or np.ndim(xc) != 2 or np.shape(xc)[1] < 2 or not len(xc):
        return None
    return float(xc[0, 1])


def current_phi_dot_mismatch(spec, sim: dict, law: KinematicLaw, path,
                             recorded: bool = False) -> float:
    """Largest ``|dr_d/dx . (R(psi_c)^T V_c, 0)|`` on the run: the part of the true
    ``phi_dot`` the controller misses because it does not know the current [rad/s^2].
    ``recorded``: the path errors, ``psi_c`` and ``kappa`` are taken from ``sim``
    (``errors``, ``path_heading``, ``kappa``: signals recomputed or trusted, the same
    :func:`pfctl.guidance.path_errors` at the same states) instead of evaluated again."""
    from .. import ad
    from ..guidance import path_errors

    c = spec.simulation.plant.current
    if c.speed == 0:
        return 0.0
    Vc = c.speed * np.array([np.cos(c.direction), np.sin(c.direction)])
    if recorded:
        err = np.asarray(sim["errors"], float)
        s1, y1, psi_f = err[:, 0], err[:, 1], err[:, 2]
        psi_c, kappa = np.asarray(sim["path_heading"], float), np.asarray(sim["kappa"])
    else:
        s1, y1, psi_f, psi_c, kappa = path_errors(sim["eta"], sim["s"], path,
                                                  heading_branch(sim))
    cs, sn = np.cos(psi_c), np.sin(psi_c)
    ds1 = cs * Vc[0] + sn * Vc[1]
    dy1 = -sn * Vc[0] + cs * Vc[1]
    r = law.yaw_rate(ad.Dual(s1, ds1), ad.Dual(y1, dy1), ad.Dual(psi_f, 0.0 * s1),
                     ad.Dual(kappa, 0.0 * s1))[0]
    return float(np.max(np.abs(r.der)))


def _tolerances(spec, sim_attrs: dict) -> tuple[float, float]:
    """The integrator tolerances the run was made with: the file's, else the spec's."""
    a = sim_attrs or {}
    try:
        rtol, atol = float(a["integrator_rtol"]), float(a["integrator_atol"])
        if np.isfinite(rtol) and np.isfinite(atol) and rtol > 0 and atol > 0:
            return rtol, atol
    except (KeyError, TypeError, ValueError):
        pass
    return float(spec.simulation.rtol), float(spec.simulation.atol)


def _replay(loop, sim, spec, rtol: float, atol: float) -> dict | None:
    """:func:`.recompute.replay_sampled` of a sampled run whose raw state is complete and
    whose sample times increase; None for a continuous run (or one the recomputation of
    the signals fails anyway)."""
    T = float(spec.simulation.sample_time)
    if T <= 0:
        return None
    X, _ = state_rows(loop, sim)
    t = np.asarray(sim["t"], float)
    if X is None or len(t) < 2 or not np.all(np.diff(t) > 0):
        return None
    return replay_sampled(loop.started(X[0]), t, X, T, float(spec.simulation.delay),
                          rtol, atol)


def verify_run(spec, design, sim=None, sim_attrs=None, A_of_theta=None,
               run_only: bool = False, trusted: bool = False,
               envelope: bool = True) -> list[Check]:
    """Every check the files support. ``A_of_theta`` overrides the vessel model's A.

    ``sim``: the run's signals (a ``sim.h5``'s datasets or a trajectory's ``data``); only
    its raw state (``t, eta, nu, xc``, the lagged ``thrust``) is trusted, every other
    signal is recomputed and compared ("recorded signals"). ``run_only``: only the checks
    of the run, without the run-independent ones that ``verify_run(spec, design)`` gives
    (a sweep computes those once per design).

    ``trusted``: ``sim`` is a trajectory this process has just simulated and recorded
    (:func:`pfctl.simulate.simulate_many`: the states from the integrator, every derived
    signal evaluated from them by :func:`pfctl.trajectory.record` on the reference loop,
    the function the recomputation calls): its signals are used as they are, not
    recomputed ("recorded signals" then says so), and the start's closest path point is
    the run's ``s[0]`` (set by the same closest-point search). Everything that checks the
    integration stays independent of the engine: "closed-loop solution" evaluates the
    reference loop's derivative at the states, and every certificate check reads the
    signals of the reference loop. A file is never trusted.

    ``envelope=False``: without the envelope check (a sweep that runs it later, once the
    design's envelope level is known: :func:`check_envelope` is the last check).
    """
    from ..simulate import build_loop

    model = build(spec)
    ves = model.vessel
    A_of_theta = A_of_theta or ves.A_at
    B_of_theta = ves.B_at if ves.inertia_uncertain else None
    v = spec.verify
    grid = parameter_grid(design, v.grid_points, ves.q_range,
                          v.q_points if ves.inertia_uncertain else 2)
    law = model.guidance
    checks = [] if run_only and sim is not None else [
              check_c2(design, A_of_theta, grid, B_of_theta),
              check_c3(design, A_of_theta, grid, B_of_theta),
              *([check_descriptor(design)]
                if design.attrs.get("c2_form") == "descriptor" else []),
              check_c1(law, design.attrs, v.samples, v.seed),
              check_identity(law, design.attrs, v.samples, v.seed),
              check_design_spec(spec, design, model),
              check_sampling(spec, design, ves, law, model.path, sim)]
    if sim is None:
        return checks
    loop = build_loop(spec, design)
    attrs = dict(sim_attrs or {})
    rtol, atol = _tolerances(spec, attrs)
    replay = _replay(loop, sim, spec, rtol, atol)
    rec, chk = (_trusted_signals(loop, sim) if trusted and replay is None
                else recompute_signals(loop, sim, replay))
    checks.append(chk)
    if rec is None:
        return checks
    checks.append(check_start(spec, rec))
    sim = rec  # from here on, only recomputed numbers
    sim["kappa"] = model.path.curvature(sim["s"])
    X, _ = state_rows(loop, sim)
    assert X is not None  # recompute_signals returned signals: the state is complete
    loop = loop.started(X[0])
    window = min(KINK_WINDOW_STEPS * mean_step(attrs), KINK_WINDOW_MAX)
    f_max = loop.allocator.thrusters.f_max if loop.allocator is not None else None
    if replay is not None:  # the rhs jumps at every hold piece: replayed, not Simpson
        checks.append(check_replay(sim["t"], X, replay["defect"], rtol, atol))
    else:
        with np.errstate(all="ignore"):
            F = loop.rhs(X)
        kink = kinks(sim, _curvature_jumps(sim), model.path, f_max,
                     loop.n_thrust_states > 0, y1_dot=y1_rate(sim, F, IX_S),
                     y1_floor=SOLUTION_FACTOR * atol)
        checks.append(check_solution(loop, sim["t"], X, rtol, atol, kink, window, F=F))
    d = mismatch_vectors(spec, sim, design.p_range, ves)  # ves: build(spec)'s
    attrs["d_vectors"] = d
    attrs["model_mismatch"] = mismatch_samples(spec, sim, design.P, design.p_range, d)
    attrs["model_mismatch_max"] = float(attrs["model_mismatch"].max())
    attrs["thrust_lag"] = bool(spec.simulation.allocation and ves.thrusters is not None
                               and np.any(ves.thrusters.time_constant > 0))
    attrs["tau_max"] = ves.tau_max.tolist()  # the spec's limits, not the file's
    attrs["thrust_max"] = (ves.thrusters.f_max.tolist()
                           if spec.simulation.allocation and ves.thrusters is not None
                           else [])
    if spec.simulation.law == "feedforward_current" and "Vc_hat" in sim:
        from .current import check_current

        checks.extend(check_current(spec, design, sim, attrs))
    else:
        attrs["current_phi_dot_max"] = current_phi_dot_mismatch(spec, sim, law, model.path,
                                                                recorded=True)
        checks.append(check_trajectory(sim, attrs, design, spec, A_of_theta, grid,
                                       B_of_theta))
    if attrs["thrust_lag"] and ves.thrusters is not None:
        checks.append(check_thruster_lag(spec, design, ves, law, model.path, sim, attrs))
    checks.append(check_derivative(sim, v.derivative_rtol, attrs)
                  if spec.simulation.sample_time == 0
                  else check_derivative_sampled(sim, v.derivative_rtol, spec.simulation))
    checks.append(performance(sim, attrs, spec, model.path, ves.length))
    if v.envelope and envelope:  # with the run: start_inside and the run inside belong to it
        checks.append(check_envelope(spec, design, sim, s_start=float(sim["s"][0])
                                     if trusted and len(sim["s"]) else None))
    return checks


def _trusted_signals(loop, sim: dict) -> tuple[dict | None, Check]:
    """The signals of an in-memory run as they are (``verify_run(trusted=True)``), and the
    "recorded signals" check that says so; a state the loop lacks fails as in
    :func:`.recompute.recompute_signals`."""
    name = "recorded signals"
    t, _, refused = checked_states(loop, sim)
    if refused is not None:
        return None, refused
    return dict(sim, t=t), Check(name, PASS, None, "-", "in memory: recorded from the "
                                 "integrated states by the reference loop in this process "
                                 "(not recomputed)", {"trusted": True})


def check_envelope(spec, design, sim=None, s_start: float | None = None) -> Check:
    """The certified envelope (docs/theory.md sec. 6.10), rechecked on samples, and the run
    inside it; ``detail`` is the ``envelope`` block of verify.json. :func:`verify_run`
    adds it when there is a run (a sweep's design-only checks then hold no start);
    ``pfctl verify`` on a design alone adds it without the run."""
    from .. import envelope

    block, status, summary = envelope.verify_block(design, spec, sim, s_start=s_start)
    bound = block.get("thrust_bound") or [1.0]
    where = ("start inside" if block["start_inside"] else "start outside") + (
        f", inside from t={block['run']['enters_envelope_at']:.1f} s" if "run" in block
        else "")
    return Check("envelope", Status(status), 1.0 - max(bound), where, summary, block)
