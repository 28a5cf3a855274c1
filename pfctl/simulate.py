"""Integrate the closed loop (error-controlled) into one :class:`Trajectory`.

Method ``auto``: explicit Dormand-Prince 5(4) (:mod:`pfctl.ode`) for the feedforward law
(physical gains are not stiff), scipy's LSODA (switches to BDF when stiff) for the paper's
law. The integrators call the scalar kernel (:mod:`pfctl.kernel`), the reference
``ClosedLoop.rhs`` in plain floats; the signals are recorded afterwards from the reference,
vectorized over the samples. Divergence (|y1| or |nu| beyond the spec's limits, or a
non-finite state) ends the run with a report and the partial trajectory. On open paths the
run ends when the target reaches the end of the path.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from math import isfinite

import numpy as np

from . import paths as paths_mod, vessel as vessel_mod
from .allocation import Allocator
from .closedloop import IX_NU, IX_S, ClosedLoop
from .control import Controller
from .guidance import KinematicLaw, path_errors
from .kernel import make_path_errors, make_rhs
from .ode import dopri5
from .spec import Spec

SIGNALS = ("t", "eta", "nu", "s", "path_xy", "path_heading", "errors", "delta", "r_c",
           "tau_cmd", "tau", "thrust", "thrust_cmd", "V1", "V1dot", "phi", "z", "saturated")


@dataclass(frozen=True)
class Trajectory:
    """A simulated run sampled at the output rate; arrays share the leading time axis."""

    data: dict
    attrs: dict = field(default_factory=dict)

    def __getitem__(self, key):
        return self.data[key]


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
    cur = sim.plant.current
    current = cur.speed * np.array([np.cos(cur.direction), np.sin(cur.direction)])
    truth = None
    if sim.plant.model == "truth":
        truth = vessel_mod.truth_plant(ves, sim.plant.M_scale, sim.plant.D_scale, current,
                                       q=sim.plant.q)
    alloc = None
    tc = None
    if sim.allocation and ves.thrusters is not None:
        alloc = Allocator(ves.thrusters, ves.tau_max)
        if np.any(ves.thrusters.time_constant > 0):
            tc = ves.thrusters.time_constant
    baseline = None
    if sim.controller == "ilos_pid":
        from .baseline import BaselineController

        baseline = BaselineController.from_spec(sim.baseline, spec.guidance.u_d, ves)
    return ClosedLoop(controller=ctrl, path=path, vessel=ves, truth=truth, allocator=alloc,
                      limit=sim.allocation, current=current, time_constant=tc,
                      baseline=baseline)


def _events(loop: ClosedLoop, spec: Spec):
    """Terminal events of a run, on one state each, in floats (:mod:`pfctl.kernel`'s path
    errors); a non-finite state is evaluated by the array expressions, which give NaN."""
    sim = spec.simulation
    errors = make_path_errors(loop.path)
    length = loop.vessel.length

    def cross_track(t, X):
        x, y, psi = X[:3].tolist()
        s = float(X[IX_S])
        if isfinite(x + y + psi + s):
            return sim.max_cross_track - abs(errors(x, y, psi, s)[1])
        _, y1, *_ = path_errors(X[:3], s, loop.path)
        return sim.max_cross_track - abs(float(y1))

    def speed(t, X):
        u, v, r = X[IX_NU].tolist()
        if isfinite(u + v + r):
            return sim.max_speed - max(abs(u), abs(v), abs(r * length))
        return sim.max_speed - float(np.max(np.abs(X[IX_NU] * [1, 1, length])))

    def finite(t, X):
        return 1.0 if all(map(isfinite, X.tolist())) else -1.0

    evs = [cross_track, speed, finite]
    if not loop.path.closed:
        def path_end(t, X):
            return loop.path.length - X[IX_S] - 1e-6
        evs.append(path_end)
    for e in evs:
        e.terminal = True
        e.direction = -1
    return evs


EVENT_NAMES = ("cross_track_limit", "speed_limit", "non_finite", "path_end")
"""The terminal events of a run, in the order :func:`_events` returns them."""


def event_outcome(name: str, t_end: float, sim) -> tuple[str, str]:
    """``(status, message)`` of a run ended by the terminal event ``name`` at ``t_end``."""
    if name == "path_end":
        return "completed", f"target reached the end of the path at {t_end:.1f} s"
    what = {"cross_track_limit": f"|y1| exceeded {sim.max_cross_track:g} m",
            "speed_limit": f"|nu| exceeded {sim.max_speed:g} m/s",
            "non_finite": "state became non-finite"}[name]
    return "diverged", f"{what} at t = {t_end:.2f} s"


def pick_method(spec: Spec) -> str:
    m = spec.simulation.method
    if m != "auto":
        return m
    return "DOPRI5" if spec.simulation.law == "feedforward" else "LSODA"


def integrate(loop: ClosedLoop, spec: Spec, rhs=None):
    """Integrate one run; returns ``(t, X, status, message, stats)``.

    ``rhs(t, X)``: the right-hand side to integrate; default the scalar kernel of
    :func:`pfctl.kernel.make_rhs` (equal to ``loop.rhs`` to round-off, ~20 times faster;
    ``loop.rhs`` itself for the ILOS + PID baseline). Pass ``loop.rhs`` for the reference.
    """
    sim = spec.simulation
    i0 = sim.initial
    X0 = loop.initial_state(np.array([i0.x, i0.y, i0.psi]), np.array([i0.u, i0.v, i0.r]))
    n_out = int(np.floor(sim.t_final * sim.output_rate + 1e-9)) + 1
    t_eval = np.linspace(0.0, (n_out - 1) / sim.output_rate, n_out)
    method = pick_method(spec)
    evs = _events(loop, spec)
    fun = make_rhs(loop) if rhs is None else rhs
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):
        if method == "DOPRI5":
            sol = dopri5(fun, (0.0, t_eval[-1]), X0, t_eval, rtol=sim.rtol,
                         atol=sim.atol, events=evs)
        else:
            from scipy.integrate import solve_ivp  # ~1 s to import: only when asked for

            sol = solve_ivp(fun, (0.0, t_eval[-1]), X0, method=method, t_eval=t_eval,
                            rtol=sim.rtol, atol=sim.atol, events=evs, dense_output=False)
    wall = time.perf_counter() - t0
    status, message = "completed", "reached t_final"
    t_end = float(sol.t[-1]) if sol.t.size else 0.0
    for name, te in zip(EVENT_NAMES, sol.t_events or []):
        if len(te):
            t_end = float(te[0])
            status, message = event_outcome(name, t_end, sim)
            break
    if not sol.success and status == "completed":
        status, message = "diverged", f"integrator failed at t = {t_end:.2f} s: {sol.message}"
    X = sol.y if method == "DOPRI5" else sol.y.T
    keep = np.all(np.isfinite(X), axis=1)
    stats = dict(method=method, nfev=int(sol.nfev), njev=int(getattr(sol, "njev", 0) or 0),
                 nlu=int(getattr(sol, "nlu", 0) or 0), wall_time=wall,
                 rtol=sim.rtol, atol=sim.atol, t_end=t_end)
    return sol.t[keep], X[keep], status, message, stats


def record(loop: ClosedLoop, t, X) -> dict:
    """Every recorded signal at the sample times (evaluated, not integrated), one sample at
    a time through ``loop.evaluate``: the plain reference that the vectorized
    :func:`record_vectorized` (used by :func:`simulate`) is tested against."""
    rows = [loop.evaluate(ti, Xi) for ti, Xi in zip(t, X)]
    n = len(rows)
    out = {k: np.empty((n,) + np.shape(v)) for k, v in
           [("tau_cmd", np.zeros(3)), ("tau", np.zeros(3))]}
    nthr = loop.allocator.thrusters.n if loop.allocator is not None else 0
    data = dict(
        t=np.asarray(t, float), eta=X[:, 0:3].copy(), nu=X[:, 3:6].copy(), s=X[:, IX_S].copy(),
        path_xy=np.empty((n, 2)), path_heading=np.empty(n), errors=np.empty((n, 3)),
        delta=np.empty(n), r_c=np.empty(n), tau_cmd=out["tau_cmd"], tau=out["tau"],
        thrust=np.empty((n, nthr)), thrust_cmd=np.empty((n, nthr)), V1=np.empty(n),
        V1dot=np.empty(n), phi=np.empty((n, 3)), z=np.empty((n, 3)),
        saturated=np.zeros(n, dtype=bool),
    )
    for i, sig in enumerate(rows):
        data["path_xy"][i] = loop.path.point(X[i, IX_S])
        data["path_heading"][i] = sig["psi_c"]
        data["errors"][i] = (sig["s1"], sig["y1"], sig["psi_f"])
        data["delta"][i] = sig["delta"]
        data["r_c"][i] = sig["kappa"] * sig["s_dot_applied"]
        data["tau_cmd"][i] = sig["tau_cmd"]
        data["tau"][i] = sig["tau"]
        data["phi"][i] = sig["phi"]
        data["z"][i] = sig["z"]
        if nthr:
            data["thrust"][i] = sig["f"]
            data["thrust_cmd"][i] = sig["f_cmd"]
        V1, V1dot = loop.V1_and_rate(sig)
        data["V1"][i], data["V1dot"][i] = V1, V1dot
    if nthr:
        data["saturated"] = loop.allocator.saturated(data["thrust_cmd"], rtol=1e-6)
    else:
        data["saturated"] = np.any(np.abs(data["tau_cmd"]) >= loop.vessel.tau_max, axis=1)
    return data


def record_vectorized(loop: ClosedLoop, t, X) -> dict:
    """:func:`record` in one vectorized pass over the samples (same signals, to round-off;
    tested against :func:`record`)."""
    from .batch import BatchLoop, record_batch

    return record_batch(BatchLoop.from_loop(loop), [(t, X)])[0]


def simulate(spec: Spec, design) -> Trajectory:
    """Build the loop, integrate it and record every signal."""
    loop = build_loop(spec, design)
    t, X, status, message, stats = integrate(loop, spec)
    data = record_vectorized(loop, t, X)
    sim = spec.simulation
    attrs = dict(law=sim.law, plant=sim.plant.model, status=status, message=message,
                 t_final=sim.t_final, output_rate=sim.output_rate,
                 tau_max=loop.vessel.tau_max.tolist(),
                 thrust_max=(loop.allocator.thrusters.f_max.tolist()
                             if loop.allocator is not None else []),
                 **{f"integrator_{k}": v for k, v in stats.items()})
    if sim.controller != "kaminer":  # kaminer output unchanged; V1, V1dot are NaN here
        attrs["controller"] = sim.controller
    return Trajectory(data, attrs)
