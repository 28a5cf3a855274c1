"""Terminal events of a single run (:func:`pfctl.simulate.integrate`): the limits on the
cross-track error and the speed, a non-finite state, the end of an open path, and the
evaluation budget of scipy's methods. On one state each, in floats (:mod:`pfctl.kernel`'s
path errors); a non-finite state is evaluated by the array expressions, which give NaN.
"""

from __future__ import annotations

from math import isfinite
from typing import TYPE_CHECKING

import numpy as np

from .closedloop import IX_NU, IX_S, ClosedLoop
from .guidance import path_errors
from .kernel import make_path_errors
from .trajectory import EVENT_NAMES

if TYPE_CHECKING:  # annotations only: no pydantic on the simulate path
    from .spec import Spec


def events(loop: ClosedLoop, spec: Spec):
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
        e.terminal = True  # type: ignore[attr-defined]  # scipy solve_ivp event flags
        e.direction = -1  # type: ignore[attr-defined]
    return evs


def events_lists(loop: ClosedLoop, spec: Spec):
    """:func:`events` on state lists (for :func:`pfctl.ode.dopri5_fast`): the same
    values; a non-finite state goes to the array expressions as there."""
    sim = spec.simulation
    errors = make_path_errors(loop.path)
    length = loop.vessel.length
    max_ct, max_speed = sim.max_cross_track, sim.max_speed
    arrays = events(loop, spec)
    i_u, i_v, i_r = range(IX_NU.start, IX_NU.stop)

    def cross_track(t, X):
        x, y, psi, s = X[0], X[1], X[2], X[IX_S]
        if isfinite(x + y + psi + s):
            return max_ct - abs(errors(x, y, psi, s)[1])
        return arrays[0](t, np.array(X))

    def speed(t, X):
        u, v, r = X[i_u], X[i_v], X[i_r]
        if isfinite(u + v + r):
            return max_speed - max(abs(u), abs(v), abs(r * length))
        return arrays[1](t, np.array(X))

    def finite(t, X):
        return 1.0 if all(map(isfinite, X)) else -1.0

    evs = [cross_track, speed, finite]
    if not loop.path.closed:
        path_len = loop.path.length

        def path_end(t, X):
            return path_len - X[IX_S] - 1e-6
        evs.append(path_end)
    return evs


def budget_event(counter: list, limit: int):
    """A terminal event for scipy's solve_ivp that fires once ``counter[0]`` (right-hand
    side evaluations) exceeds ``limit``: ``+1`` before, then ``t_cut - t`` with ``t_cut``
    between the last two accepted steps, so that the solver's root finder stops the run
    cleanly inside the step where the budget ran out (and keeps the samples so far)."""
    state = {"t_prev": 0.0, "t_cut": None}

    def budget(t, X):
        if state["t_cut"] is None:
            if counter[0] <= limit:
                state["t_prev"] = t
                return 1.0
            state["t_cut"] = 0.5 * (state["t_prev"] + t)
        return state["t_cut"] - t

    budget.terminal = True  # type: ignore[attr-defined]
    budget.direction = -1  # type: ignore[attr-defined]
    return budget


def limits_at_start(evs, X0) -> str | None:
    """The message of the first terminal limit (|y1|, |nu|, finiteness) the initial state
    already violates, else None: events fire on a crossing only (issue 17, D05)."""
    for name, e in zip(EVENT_NAMES[:3], evs[:3]):
        if not e(0.0, X0) >= 0:
            return name
    return None


