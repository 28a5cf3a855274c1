"""Integrate the closed loop (error-controlled) into :class:`pfctl.trajectory.Trajectory`.

Method ``auto``: explicit Dormand-Prince 5(4) (:mod:`pfctl.ode`) for the feedforward law
(physical gains are not stiff), scipy's LSODA (switches to BDF when stiff) for the paper's
law. A single run integrates the scalar kernel (:mod:`pfctl.kernel`) when the kernel covers
the loop (``kernel.covers``), else the vectorized reference ``ClosedLoop.rhs`` on one row;
which one is recorded in the statistics (``integrator_rhs``). Many runs that share a design
(:func:`simulate_many`) are integrated together by :func:`pfctl.ode.dopri5_rows` on the
vectorized reference, one row per scenario. The signals are recorded afterwards from the
reference, vectorized over the samples (:func:`pfctl.trajectory.record`). Divergence (|y1|
or |nu| beyond the spec's limits, or a non-finite state) ends the run with a report and the
partial trajectory. On open paths the run ends when the target reaches the end of the path.
"""

from __future__ import annotations

import json
import time
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from . import paths as paths_mod
from . import vessel as vessel_mod
from .closedloop import ClosedLoop
from .control import Controller
from .guidance import KinematicLaw
from .kernel import covers, make_rhs
from .ode import dopri5, dopri5_fast, dopri5_rows
from .simevents import budget_event, events, events_lists, limits_at_start  # noqa: F401
from .trajectory import (  # noqa: F401
    EVENT_NAMES,
    SIGNALS,
    IntegratorStats,
    RhsKind,
    RunStatus,
    Trajectory,
    event_outcome,
    record,
)

if TYPE_CHECKING:  # annotations only: no pydantic on the simulate path
    from .spec import Spec

BATCHED_METHODS = ("DOPRI5", "RK45")
"""Methods :func:`simulate_many` integrates in batches (by the scheme of
:func:`pfctl.ode.dopri5`: exact for DOPRI5, within the tolerances for scipy's RK45);
others run one at a time."""
BATCH_MIN = 19
"""Smallest group worth a batch on the reference engine (the sweep passes it to
:func:`simulate_many` as ``batch_min``; the compiled engine takes any size). Measured on
sweep_mc (CPU per scenario, issue 16): scalar kernel 102 ms; batched 1502 (1 row), 427
(4), 115 (16), 41 ms (64), about ``17 + 1570/k``, equal at k = 18.4. The choice depends
only on the group, so a study with fixed chunks stays reproducible."""
MAX_STEPS = 100_000
"""Step budget: accepted steps after which a run ends as ``failed`` (:func:`pfctl.ode.dopri5`,
:func:`pfctl.ode.dopri5_rows`). A physical run takes about one step per second of
simulated time (the paper circle: 257 steps for 400 s), so this covers t_final up to
~1e5 s; on two shared cores the kernel costs ~0.1 ms a step, so the budget ends a stiff or
badly scaled run within about 10 s of wall time."""
MAX_RHS_CALLS = 400_000
"""Budget of right-hand-side evaluations for scipy's methods (LSODA, Radau, BDF, RK45,
DOP853), which count no steps of their own: a terminal event ends the run there."""
MAX_SECONDS = 8.0
"""Wall-time budget of one integration [s]: a last resort, for a right-hand side that is
slow per call (a saturated allocation solves a least-squares problem at every call); the
step and evaluation budgets are the deterministic ones."""
MIN_STEP = 1e-12
"""Smallest step relative to max(1, |t|) [-] (:func:`pfctl.ode.dopri5` and LSODA's
``min_step``): below it the step cannot change ``t`` in float64 by more than ~1e4 ulp."""


class Integration(NamedTuple):
    """What :func:`integrate` returns (unpacks as ``t, X, status, message, stats``)."""

    t: np.ndarray
    X: np.ndarray
    """(n_samples, n_states), finite samples only."""
    status: RunStatus
    message: str
    stats: IntegratorStats


def _current(sim) -> np.ndarray:
    cur = sim.plant.current
    return cur.speed * np.array([np.cos(cur.direction), np.sin(cur.direction)])


def _truth(ves, sim, current):
    if sim.plant.model != "truth":
        return None
    return vessel_mod.truth_plant(ves, sim.plant.M_scale, sim.plant.D_scale, current,
                                  q=sim.plant.q)


def build_loop(spec: Spec, design) -> ClosedLoop:
    """The closed loop a spec and its design describe."""
    ves = vessel_mod.from_spec(spec.vessel)
    path = paths_mod.from_spec(spec.path)
    kin = KinematicLaw.from_spec(spec.guidance)
    p_min, p_max = design.p_range
    ctrl = Controller(law=spec.simulation.law, kin=kin, vessel=ves, W_ends=design.W_ends(),
                      P=design.P, Kz=design.Kz_law, mu=float(design.attrs["mu"]),
                      p_min=p_min, p_max=p_max)
    sim = spec.simulation
    current = _current(sim)
    truth = _truth(ves, sim, current)
    alloc = None
    tc = None
    if sim.allocation and ves.thrusters is not None:
        from .allocation import Allocator

        alloc = Allocator(ves.thrusters, ves.tau_max)
        if np.any(ves.thrusters.time_constant > 0):
            tc = ves.thrusters.time_constant
    baseline = None
    if sim.controller == "ilos_pid":
        from .baseline import BaselineController

        baseline = BaselineController.from_spec(sim.baseline, spec.guidance.u_d, ves)
    claw = None
    if sim.law == "feedforward_current" and baseline is None:
        from . import current as current_mod

        claw = current_mod.from_spec(spec.design, ctrl, path)
    return ClosedLoop(controller=ctrl, path=path, vessel=ves, truth=truth, allocator=alloc,
                      limit=sim.allocation, current=current, time_constant=tc,
                      baseline=baseline, current_law=claw,
                      current_turn=sim.plant.current.turn_rate)


def pick_method(spec: Spec) -> str:
    m = spec.simulation.method
    if m != "auto":
        return m
    return "DOPRI5" if spec.simulation.law != "paper" else "LSODA"


def _t_eval(sim) -> np.ndarray:
    n_out = int(np.floor(sim.t_final * sim.output_rate + 1e-9)) + 1
    return np.linspace(0.0, (n_out - 1) / sim.output_rate, n_out)


def start(loop: ClosedLoop, spec: Spec) -> tuple[ClosedLoop, np.ndarray]:
    """The initial state of ``spec`` and ``loop`` with its heading branch ``k0`` fixed by
    it (:meth:`pfctl.closedloop.ClosedLoop.started`, docs/theory.md sec. 3.5)."""
    i0 = spec.simulation.initial
    X0 = loop.initial_state(np.array([i0.x, i0.y, i0.psi]), np.array([i0.u, i0.v, i0.r]))
    return loop.started(X0), X0


def integrate(loop: ClosedLoop, spec: Spec, rhs=None) -> Integration:
    """Integrate one run.

    ``rhs(t, X)``: the right-hand side to integrate; default the scalar kernel of
    :func:`pfctl.kernel.make_rhs` when it covers ``loop`` (equal to ``loop.rhs`` to
    round-off, ~20 times faster), else the reference ``loop.rhs`` (the ILOS + PID
    baseline). The choice is ``stats.rhs``; a given ``rhs`` is recorded as the reference
    when it is ``loop.rhs`` (then the rhs of ``loop`` with its heading branch fixed,
    :func:`start`), as the kernel otherwise (it must come from a started loop).
    """
    sim = spec.simulation
    given = loop
    loop, X0 = start(loop, spec)
    t_eval = _t_eval(sim)
    method = pick_method(spec)
    evs = events(loop, spec)
    stats0 = dict(method=method, njev=0, nlu=0, wall_time=0.0, rtol=sim.rtol, atol=sim.atol,
                  t_end=0.0, rhs=RhsKind.KERNEL if rhs is None and covers(loop)
                  else RhsKind.REFERENCE)
    at_start = limits_at_start(evs, X0)
    if at_start is not None:
        status, message = event_outcome(at_start, 0.0, sim)
        return Integration(t_eval[:1], X0[None, :], status, message + " (initial state "
                           "beyond the limit)", IntegratorStats(nfev=0, **stats0))
    if rhs is None:
        kind = RhsKind.KERNEL if covers(loop) else RhsKind.REFERENCE
        fun = make_rhs(loop) if kind is RhsKind.KERNEL else loop.rhs
    else:
        reference = rhs == given.rhs or rhs == loop.rhs
        fun = loop.rhs if reference else rhs
        kind = RhsKind.REFERENCE if reference else RhsKind.KERNEL
    t0 = time.perf_counter()
    budget_hit = False
    with np.errstate(all="ignore"):
        if method == "DOPRI5":  # dopri5 bitwise, events in floats, samples at the end
            sol = dopri5_fast(fun, (0.0, t_eval[-1]), X0, t_eval, rtol=sim.rtol,
                              atol=sim.atol, events=events_lists(loop, spec),
                              max_steps=MAX_STEPS, max_seconds=MAX_SECONDS)
        else:
            from scipy.integrate import solve_ivp  # ~1 s to import: only when asked for

            calls = [0]
            inner = fun
            deadline = time.perf_counter() + MAX_SECONDS

            def fun(t, X):  # noqa: F811 - counts the evaluations for the budget
                calls[0] += 1
                if calls[0] % 64 == 0 and time.perf_counter() > deadline:
                    calls[0] = max(calls[0], MAX_RHS_CALLS + 1)  # the wall budget ran out
                return inner(t, X)

            kw = {"min_step": MIN_STEP} if method == "LSODA" else {}
            sol = solve_ivp(fun, (0.0, t_eval[-1]), X0, method=method, t_eval=t_eval,
                            rtol=sim.rtol, atol=sim.atol,
                            events=[*evs, budget_event(calls, MAX_RHS_CALLS)],
                            dense_output=False, **kw)
            budget_hit = len(sol.t_events[-1]) > 0
            sol.t_events = sol.t_events[:-1]
    wall = time.perf_counter() - t0
    status, message = RunStatus.COMPLETED, "reached t_final"
    t_end = float(sol.t[-1]) if sol.t.size else 0.0
    for name, te in zip(EVENT_NAMES, sol.t_events or []):
        if len(te):
            t_end = float(te[0])
            status, message = event_outcome(name, t_end, sim)
            break
    if budget_hit and status is RunStatus.COMPLETED:
        status = RunStatus.FAILED
        message = (f"integrator budget ({MAX_RHS_CALLS} right-hand-side evaluations or "
                   f"{MAX_SECONDS:g} s) exhausted at t = {t_end:.4g} s of {sim.t_final:g} s: "
                   "the loop is stiff or badly scaled (gains, Kz, tolerances)")
    elif not sol.success and status is RunStatus.COMPLETED:
        status = RunStatus.FAILED
        message = f"integrator failed at t = {t_end:.4g} s: {_diagnosis(sol.message)}"
    X = sol.y if method == "DOPRI5" else sol.y.T
    keep = np.all(np.isfinite(X), axis=1)
    stats = IntegratorStats(method=method, nfev=int(sol.nfev),
                            njev=int(getattr(sol, "njev", 0) or 0),
                            nlu=int(getattr(sol, "nlu", 0) or 0), wall_time=wall,
                            rtol=sim.rtol, atol=sim.atol, t_end=t_end, rhs=kind)
    return Integration(sol.t[keep], X[keep], status, message, stats)


def _diagnosis(message: str) -> str:
    """The integrator's message with what it means for a user."""
    if "too many steps" in message:
        return (f"step budget of {MAX_STEPS} steps exhausted: the loop is stiff or badly "
                "scaled (gains, Kz, tolerances)")
    if "underflow" in message or "too small" in message.lower():
        return (f"{message}: the step fell below {MIN_STEP:g} x max(1, |t|) (stiff loop, or "
                "tolerances too tight for float64)")
    return message


def _meta(spec: Spec, loop: ClosedLoop) -> dict:
    sim = spec.simulation
    meta = dict(law=sim.law, plant=sim.plant.model, t_final=sim.t_final,
                output_rate=sim.output_rate, tau_max=loop.vessel.tau_max.tolist(),
                thrust_max=(loop.allocator.thrusters.f_max.tolist()
                            if loop.allocator is not None else []))
    if sim.controller != "kaminer":  # kaminer output unchanged; V1, V1dot are NaN here
        meta["controller"] = sim.controller
    return meta


def simulate(spec: Spec, design) -> Trajectory:
    """Build the loop, integrate it and record every signal (sampled:
    :func:`simulate_sampled`)."""
    loop = start(build_loop(spec, design), spec)[0]
    if spec.simulation.sample_time > 0:
        return simulate_sampled(spec, design, loop)
    run = integrate(loop, spec)
    with np.errstate(all="ignore"):  # a diverging run's last samples may overflow
        data = record(loop, [(run.t, run.X)])[0]
    meta = _meta(spec, loop)
    if run.status is RunStatus.FAILED:
        meta["partial"] = True
    return Trajectory(**data, status=run.status, message=run.message, stats=run.stats,
                      meta=meta)


# --------------------------------------------------------------------------- many runs
def batch_key(spec: Spec) -> str:
    """Specs with equal keys can be integrated in one batch: everything but the initial
    state and the plant's scale errors and current must agree."""
    d = spec.model_dump(mode="json")
    sim = d["simulation"]
    sim.pop("initial")
    for k in ("M_scale", "D_scale"):
        sim["plant"].pop(k)
    for k in ("speed", "direction"):  # a turning current adds a state: keep turn_rate
        sim["plant"]["current"].pop(k)
    return json.dumps(d, sort_keys=True)


def loop_rows(specs: list[Spec], design) -> ClosedLoop:
    """One loop for specs with the same :func:`batch_key`, one plant row per spec."""
    base = build_loop(specs[0], design)
    currents = [_current(s.simulation) for s in specs]
    truths = [_truth(base.vessel, s.simulation, c) for s, c in zip(specs, currents)]
    return base.for_rows(truths, currents)


def _integrate_rows(loop: ClosedLoop, specs: list[Spec], compiled: bool = False
                    ) -> tuple[ClosedLoop, list[Integration]]:
    """Integrate every row of ``loop`` (one per spec) together by
    :func:`pfctl.ode.dopri5_rows` (``compiled``: by :func:`pfctl.ode_jit.dopri5_rows`,
    the caller checked that it covers the loop); the specs share tolerances, output times
    and limits. Returns the loop with each row's heading branch ``k0`` fixed, and the
    runs."""
    sim = specs[0].simulation
    eta0 = np.array([(s.simulation.initial.x, s.simulation.initial.y,
                      s.simulation.initial.psi) for s in specs], float)
    nu0 = np.array([(s.simulation.initial.u, s.simulation.initial.v,
                     s.simulation.initial.r) for s in specs], float)
    X0 = loop.initial_state(eta0, nu0)
    loop = loop.started(X0)
    memo: dict = {}

    def rhs(rows, Y):
        key = memo.get("rows")
        if key is None or key.size != rows.size or np.any(key != rows):
            memo["rows"], memo["loop"] = rows.copy(), loop.take(rows)
        return memo["loop"].rhs(Y)

    def events(rows, Y):  # the events do not depend on the plant row
        return loop.events(Y, sim.max_cross_track, sim.max_speed)

    if compiled:
        from .ode_jit import dopri5_rows as engine

        results, wall = engine(loop, X0, _t_eval(sim), sim.max_cross_track, sim.max_speed,
                               rtol=sim.rtol, atol=sim.atol, max_steps=MAX_STEPS)
    else:
        results, wall = dopri5_rows(rhs, events, X0, _t_eval(sim), rtol=sim.rtol,
                                    atol=sim.atol, max_steps=MAX_STEPS)
    N = len(specs)
    out = []
    with np.errstate(all="ignore"):
        g0 = loop.events(X0, sim.max_cross_track, sim.max_speed)[:, :3]
    for i, r in enumerate(results):
        keep = np.all(np.isfinite(r.y), axis=1)
        ti, Xi = r.t[keep], r.y[keep]
        st, msg = RunStatus.COMPLETED, "reached t_final"
        te = float(ti[-1]) if ti.size else 0.0
        bad0 = np.flatnonzero(~(g0[i] >= 0))
        if bad0.size:  # beyond a limit at t = 0: events fire on crossings only (D05)
            ti, Xi, te = ti[:1], X0[i][None, :], 0.0
            st, msg = event_outcome(EVENT_NAMES[int(bad0[0])], 0.0, sim)
            msg += " (initial state beyond the limit)"
        elif r.status == "event":
            te = r.t_event
            st, msg = event_outcome(EVENT_NAMES[r.event], te, sim)
        elif r.status == "failed":
            st = RunStatus.FAILED
            msg = f"integrator failed at t = {te:.4g} s: {_diagnosis(r.message)}"
        stats = IntegratorStats(method="DOPRI5", nfev=r.nfev, njev=0, nlu=0, batch_size=N,
                                wall_time=wall / N, rtol=sim.rtol, atol=sim.atol, t_end=te,
                                rhs=RhsKind.COMPILED if compiled else RhsKind.BATCHED)
        out.append(Integration(ti, Xi, st, msg, stats))
    return loop, out


def _jit_covers(loop: ClosedLoop) -> bool:
    from .kernel_jit import uncovered  # numba's import (~0.3 s) only where it is asked for

    return uncovered(loop) is None


def simulate_many(specs: list[Spec], design, batch_min: int = 1,
                  compiled: bool = False) -> list[Trajectory]:
    """:func:`simulate` for many specs sharing ``design``, in batches.

    Specs are grouped by :func:`batch_key`. ``compiled`` (the sweep): a DOPRI5 group the
    compiled engine covers (:func:`pfctl.kernel_jit.uncovered`) is integrated by it, any
    size. Else groups whose method is in :data:`BATCHED_METHODS` and of at least
    ``batch_min`` specs together (:func:`pfctl.ode.dopri5_rows` on the vectorized
    reference), the others one at a time by :func:`simulate`. In the order of ``specs``.
    """
    out: list[Trajectory | None] = [None] * len(specs)
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(specs):
        groups.setdefault(batch_key(s), []).append(i)
    for idx in groups.values():
        group = [specs[i] for i in idx]
        method = pick_method(group[0])
        loop = loop_rows(group, design) if group[0].simulation.sample_time == 0 else None
        jit = compiled and method == "DOPRI5" and loop is not None and _jit_covers(loop)
        if not jit and (method not in BATCHED_METHODS or len(idx) < batch_min or loop is None):
            for i in idx:
                out[i] = simulate(specs[i], design)
            continue
        loop, runs = _integrate_rows(loop, group, compiled=jit)
        with np.errstate(all="ignore"):
            datas = record(loop, [(r.t, r.X) for r in runs])
        for i, s, run, data in zip(idx, group, runs, datas):
            meta = _meta(s, loop)
            if run.status is RunStatus.FAILED:
                meta["partial"] = True
            out[i] = Trajectory(**data, status=run.status, message=run.message,
                                stats=run.stats, meta=meta)
    return out


# --------------------------------------------------------------------------- sampled runs
class SampledIntegration(NamedTuple):
    """What :func:`integrate_sampled` returns: the run on the output grid and, per sample
    instant, ``t_samples`` (K,) [s], ``tau_held`` (K, 3) [N, N, N m] and ``V1_samples``
    (K,) [m^2], ``y1_samples`` (K,) [m]; ``held`` the command acting at each output
    sample (for the recording)."""

    run: Integration
    t_samples: np.ndarray
    tau_held: np.ndarray
    V1_samples: np.ndarray
    y1_samples: np.ndarray
    held: tuple


def integrate_sampled(loop: ClosedLoop, spec: Spec) -> SampledIntegration:
    """Integrate the sampled-data loop exactly between samples (docs/theory.md sec. 10).

    At ``t_k = k T`` the controller computes its command from the state
    (:meth:`ClosedLoop.sample`); ``tau`` is held (zero-order hold) from ``t_k + d`` until
    the next update arrives, with ``d = m T + f`` (a FIFO of the last ``m + 1``
    commands; ``tau_0`` is held until the first update arrives). The target speed (and
    the baseline's ``xi_dot``) is held over ``[t_k, t_{k+1})`` without delay, so
    ``s_{k+1} = s_k + T s_dot_k`` (the runtime's propagation, ``pfctl_step``). Between
    restarts at ``t_k`` and ``t_k + f`` one DOPRI5 call (:func:`pfctl.ode.dopri5`) on
    :meth:`ClosedLoop.held_rhs`, the command a parameter of the right-hand side; the
    first step of a piece is the mean step of the previous one. Thruster lags stay in
    the ODE state. The terminal events of :func:`integrate` end the run.
    """
    from .design.sampled import split_delay

    sim = spec.simulation
    T = float(sim.sample_time)
    m, frac = split_delay(T, float(sim.delay))
    loop, X = start(loop, spec)
    t_eval = _t_eval(sim)
    t_last = float(t_eval[-1])
    evs = events(loop, spec)
    n_samples = int(np.floor(t_last / T + 1e-9)) + 1
    cmds: list = []
    out_t: list = []
    out_X: list = []
    out_held: list = []
    t_k_list, tau_held, V1s, y1s = [], [], [], []
    nfev, h = 0, None
    status, message, t_end, ok = RunStatus.COMPLETED, "reached t_final", t_last, True
    j_out = 0
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):
        for k in range(n_samples):
            tk = k * T
            sig = loop.evaluate(X)
            cmd = loop.sample(X, sig)
            cmds.append(cmd)
            f_cmd, _, sig_tau = loop.actuate(cmd.tau_cmd[None], np.zeros((1, loop.n_states)))
            if f_cmd is not None:  # the allocated force (the thrust lag's target)
                sig_tau = f_cmd @ loop.allocator.thrusters.T.T
            sig_tau = sig_tau[0]
            t_k_list.append(tk)
            tau_held.append(sig_tau)
            y1s.append(float(sig["y1"]))
            V1s.append(float(loop.controller.V1(sig["s1"], sig["y1"], sig["psi_f"], sig["z"]))
                       if loop.baseline is None else np.nan)
            if len(cmds) > m + 2:
                cmds.pop(0)
            t_next = min((k + 1) * T, t_last) if k + 1 < n_samples else t_last
            late, now = cmds[max(len(cmds) - m - 2, 0)], cmds[max(len(cmds) - m - 1, 0)]
            t_f = min(tk + frac, t_next)  # the delayed update arrives (end of the run)
            pieces = ([(tk, t_f, late)] if frac > 0 else []) + [(t_f, t_next, now)]
            if k + 1 == n_samples and t_next <= tk:
                pieces = []
                if j_out < t_eval.size:  # the last output sample is this sample instant
                    out_t.append(tk)
                    out_X.append(X.copy())
                    out_held.append((now, cmd))
                    j_out += 1
            for ta, tb, c in pieces:
                if tb <= ta:
                    continue
                fun = loop.held_rhs(c.tau_cmd, cmd.s_dot, cmd.xi_dot)
                j_end = j_out
                while j_end < t_eval.size and t_eval[j_end] < tb - 1e-12:
                    j_end += 1
                last = tb >= t_last - 1e-12
                if last:
                    j_end = t_eval.size
                te = np.concatenate([t_eval[j_out:j_end], [tb]])
                sol = dopri5(fun, (ta, tb), X, te, rtol=sim.rtol, atol=sim.atol, events=evs,
                             max_steps=MAX_STEPS, first_step=h)
                nfev += int(sol.nfev)
                n_got = min(sol.t.size, j_end - j_out)
                for i in range(n_got):
                    out_t.append(float(sol.t[i]))
                    out_X.append(sol.y[i])
                    out_held.append((c, cmd))
                j_out += n_got
                if sol.nsteps:
                    h = (tb - ta) / sol.nsteps
                hit = next(((nm, float(te_[0])) for nm, te_ in zip(EVENT_NAMES, sol.t_events)
                            if len(te_)), None)
                if hit is not None:
                    t_end = hit[1]
                    status, message = event_outcome(hit[0], t_end, sim)
                    ok = False
                    break
                # dopri5 clips its last step to the piece's end; a rounding remainder of
                # ~1e-17 s after the end was reached is reported as a step underflow.
                reached = sol.t.size == te.size and "underflow" in sol.message
                if not sol.success and not reached:
                    t_end = float(sol.t[-1]) if sol.t.size else ta
                    status = RunStatus.DIVERGED
                    message = f"integrator failed at t = {t_end:.2f} s: {sol.message}"
                    ok = False
                    break
                X = sol.y[-1].copy()
            if not ok:
                break
    wall = time.perf_counter() - t0
    tX = np.asarray(out_X, float).reshape(len(out_t), loop.n_states)
    keep = np.all(np.isfinite(tX), axis=1)
    stats = IntegratorStats(method="DOPRI5", nfev=nfev, njev=0, nlu=0, wall_time=wall,
                            rtol=sim.rtol, atol=sim.atol, t_end=t_end, rhs=RhsKind.REFERENCE)
    hk = [hc for hc, kp in zip(out_held, keep) if kp]
    xi = (np.array([c.xi_dot for _, c in hk]).reshape(len(hk), -1)
          if loop.baseline is not None else None)
    held = (np.array([c.tau_cmd for c, _ in hk]).reshape(len(hk), 3),
            np.array([c.s_dot for _, c in hk], float), xi)
    run = Integration(np.asarray(out_t, float)[keep], tX[keep], status, message, stats)
    return SampledIntegration(run, np.asarray(t_k_list, float),
                              np.asarray(tau_held, float).reshape(-1, 3),
                              np.asarray(V1s, float), np.asarray(y1s, float), held)


def simulate_sampled(spec: Spec, design, loop: ClosedLoop | None = None) -> Trajectory:
    """:func:`simulate` of a sampled controller (``simulation.sample_time > 0``)."""
    loop = start(loop if loop is not None else build_loop(spec, design), spec)[0]
    r = integrate_sampled(loop, spec)
    data = record(loop, [(r.run.t, r.run.X)], held=r.held)[0]
    meta = dict(_meta(spec, loop), sample_time=float(spec.simulation.sample_time),
                delay=float(spec.simulation.delay))
    return Trajectory(**data, t_samples=r.t_samples, tau_held=r.tau_held,
                      V1_samples=r.V1_samples, y1_samples=r.y1_samples,
                      status=r.run.status, message=r.run.message,
                      stats=r.run.stats, meta=meta)
