"""Starts and states of the envelope: which specs it covers, whether a state is inside,
states with given errors, and the boundary in the ``(y1, psi_f)`` plane. No I/O.

The errors come from :func:`pfctl.guidance.path_errors` (the simulation's own), so a
change of how ``psi_f`` is measured (e.g. a continuous heading lift) reaches the envelope.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..guidance import path_errors
from .level import LAW_REASON, Envelope, compute


def built(spec) -> tuple[Any, Any, Any, Any]:
    """``(vessel, path, law, allocator)`` of a spec, from :func:`pfctl.build.build` (its
    checks included); the allocator as the simulation makes it (None without one)."""
    from ..allocation import Allocator
    from ..build import build

    model = build(spec)
    ves = model.vessel
    alloc = (Allocator(ves.thrusters, ves.tau_max)
             if spec.simulation.allocation and ves.thrusters is not None else None)
    return ves, model.path, model.guidance, alloc


def from_spec(design, spec, n: int = 41) -> Envelope:
    """:func:`compute` with the vessel, path, law and allocator a spec describes."""
    ves, path, law, alloc = built(spec)
    return compute(design, ves, path, law, alloc, n)


def not_covered(spec, model=None) -> list[str]:
    """Why the certificate does not apply to a spec's run (empty: it applies).

    ``model``: the spec's :class:`pfctl.build.Model` if already built.
    """
    from ..build import build

    s = spec.simulation
    model = model or build(spec)
    out = []
    if s.controller != "kaminer" or s.law not in ("feedforward", "feedforward_current") or (
            spec.guidance.approach_sign != "corrected"):
        out.append(LAW_REASON)
    if s.plant.model != "nominal":
        out.append("plant is not the controller's model")
    cur = s.plant.current
    if s.law == "feedforward_current":  # a constant current up to current_max is covered
        if cur.turn_rate != 0:
            out.append("a turning current is not covered (the envelope is for a constant "
                       "current)")
        if cur.speed > spec.design.current_max:
            out.append("current above design.current_max is not covered")
    elif cur.speed > 0:
        out.append("current is not covered (use simulation.law: feedforward_current)")
    th = model.vessel.thrusters
    if (s.allocation and th is not None and th.time_constant is not None
            and np.any(np.asarray(th.time_constant) > 0)):
        out.append("thruster time constants are not covered")
    k = np.asarray(model.path.k, float)
    if np.any(np.abs(np.diff(k)) > 0):
        out.append("the path has curvature joints, where V1 jumps: the envelope holds on "
                   "each segment, not across a joint")
    return out


# ------------------------------------------------------------------ a start, the plot
def start_errors(env: Envelope, path, eta, nu, s=None):
    """``(s1, y1, psi_f, z)`` of a state with the target at ``s`` (default: closest)."""
    eta, nu = np.asarray(eta, float), np.asarray(nu, float)
    s = path.closest(eta[:2]) if s is None else s
    s1, y1, psi_f, _, kappa = path_errors(eta, s, path)
    r_d = env.law.yaw_rate(s1, y1, psi_f, kappa)[0]
    z = nu - np.array([env.law.u_d, env.law.v_d, float(r_d)])
    return float(s1), float(y1), float(psi_f), z


def start_inside(env: Envelope, path, eta, nu, s=None) -> bool:
    """True when the state (``eta``, ``nu``, target at ``s`` or the closest point) lies in
    ``S_c`` (``V1 <= c``)."""
    s1, y1, psi_f, z = start_errors(env, path, eta, nu, s)
    return bool(env.V1(s1, y1, psi_f, z) <= env.level)


def boundary_y1_psi(env: Envelope, n: int = 401) -> dict:
    """The boundary of ``S_c`` at ``s1 = 0``, ``z = 0`` in the ``(y1, psi_f)`` plane, and
    the box's edges there: ``psi_f = delta(y1) +- sqrt(2 gamma (c - y1^2/2))``.

    Returns arrays [m], [rad]: ``y1``, ``psi_f_upper``, ``psi_f_lower``, ``delta``,
    ``box_y1``, ``box_psi_f_upper``, ``box_psi_f_lower``.
    """
    law, c = env.law, env.level
    r = np.sqrt(2 * c)
    y = r * np.sin(np.linspace(-np.pi / 2, np.pi / 2, n))  # dense at the ends
    w = np.sqrt(np.maximum(2 * law.gamma * (c - 0.5 * y**2), 0.0))
    d = law.delta(y)
    yb = np.linspace(-env.box["y1_max"], env.box["y1_max"], n)
    db = law.delta(yb)
    a = env.box["heading_error_max"]
    return dict(y1=y, psi_f_upper=d + w, psi_f_lower=d - w, delta=d, box_y1=yb,
                box_psi_f_upper=db + a, box_psi_f_lower=db - a)
