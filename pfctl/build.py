"""Model building: turn a validated :class:`pfctl.spec.Spec` into the numerical model.

``build(spec) -> Model`` makes the vessel, the path and the kinematic law, and runs every
check that needs a built model rather than the spec's fields alone:

- the waypoint fillets fit their legs and no waypoint turns back (the construction the
  simulation uses, so a refused path is bad input, exit 2, not a failure later);
- ``M(q)`` is positive definite at every corner of the uncertainty box (hence, being affine
  in ``q``, on all of it), and at the truth plant's ``q``.

Each refusal is one :class:`pfctl.errors.SpecError` naming the key. This module sits above
``spec``, ``vessel``, ``paths`` and ``guidance`` and below the numerics that use the model
(design, simulation, verification), so ``spec`` imports no geometry. No I/O.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from . import paths as paths_mod
from . import vessel as vessel_mod
from .errors import SpecError
from .guidance import KinematicLaw
from .paths import Path
from .vessel import Vessel

if TYPE_CHECKING:  # annotations only: no pydantic on the simulate path
    from .spec import PathSpec, Spec

PD_TOL = 1e-12
"""Smallest eigenvalue of a max-normalized inertia matrix still counted as positive [-]."""


@dataclass(frozen=True)
class Model:
    """The built model of a spec: the controller's vessel, the path and the kinematic law."""

    vessel: Vessel
    path: Path
    guidance: KinematicLaw


def build(spec: Spec, source: str | None = None) -> Model:
    """Build and check the model a spec describes.

    Parameters
    ----------
    spec : Spec
        A validated spec.
    source : str, optional
        Name of the file the spec came from, prefixed to every refusal.

    Returns
    -------
    Model
        ``vessel``, ``path`` and ``guidance`` (the kinematic law).

    Raises
    ------
    SpecError
        At ``path`` (fillets, overflow), ``vessel.uncertainty`` (``M(q)`` not positive
        definite on the box) or ``simulation.plant.q`` (not at the truth plant's ``q``).
    """
    path = build_path(spec.path, source)
    ves = build_vessel(spec, source)
    return Model(vessel=ves, path=path, guidance=KinematicLaw.from_spec(spec.guidance))


def check_model(spec: Spec, source: str | None = None, start: bool = True) -> None:
    """The checks of :func:`build`, building only what they need (for validation).

    A spec without waypoints or inertia uncertainty builds nothing here, so validating a
    spec whose numbers are valid but extreme (entries near 1e308) cannot overflow.
    ``start=False``: without :func:`check_start` (the caller checks many starts at once,
    :func:`check_starts`).
    """
    if spec.path.type == "waypoints":
        build_path(spec.path, source)
    if any(u.M_coef is not None for u in spec.vessel.uncertainty):
        build_vessel(spec, source)
    check_tau_max(spec, source)
    if start:
        check_start(spec, source)


def _start_y1(specs: list[Spec], source: str | None = None) -> np.ndarray:
    """``|y1|`` at ``t = 0`` of each spec's start; the specs share one path spec."""
    from .guidance import path_errors

    path = build_path(specs[0].path, source)
    eta = np.array([[s.simulation.initial.x, s.simulation.initial.y,
                     s.simulation.initial.psi] for s in specs], float)
    with np.errstate(all="ignore"):
        s0 = path.closest(eta[:, :2])
        return np.abs(path_errors(eta, s0, path)[1])


def check_starts(specs: list[Spec], source: str | None = None) -> list[SpecError | None]:
    """:func:`check_start` of many specs, their error (or None) each: the closest path
    points of all starts that share a path in one vectorized search (a study's expansion
    checked one start at a time, ~3 ms each). A start whose ``|y1|`` lies within 1e-9
    (relative) of ``max_cross_track`` is decided by :func:`check_start` itself, so the
    decisions and messages are those of :func:`check_start`."""
    y1 = np.full(len(specs), np.nan)
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(specs):
        groups.setdefault(s.path.model_dump_json(), []).append(i)
    for idx in groups.values():
        y1[idx] = _start_y1([specs[i] for i in idx], source)
    out: list[SpecError | None] = []
    for s, y in zip(specs, y1):
        lim = s.simulation.max_cross_track
        try:
            check_start(s, source, float(y) if y <= lim * (1 - 1e-9) else None)
            out.append(None)
        except SpecError as exc:
            out.append(exc)
    return out


def check_start(spec: Spec, source: str | None = None, y1: float | None = None) -> None:
    """The initial state lies within the run's terminal limits (issue 17, D05): the events
    fire on a crossing only, so a start beyond ``max_cross_track`` or ``max_speed`` would
    otherwise never end the run. Refused at load, naming both keys (nothing is designed or
    written); :func:`pfctl.simulate.integrate` checks the same at ``t = 0`` for sweeps.
    ``y1``: the start's ``|y1|`` [m] when the caller has it (:func:`check_starts`)."""
    sim = spec.simulation
    i0 = sim.initial
    if y1 is None:
        y1 = float(_start_y1([spec], source).max())
    if not y1 <= sim.max_cross_track:
        raise SpecError("simulation.initial", f"the start is {y1:.6g} m off the path (|y1| at "
                        f"t = 0), beyond simulation.max_cross_track = {sim.max_cross_track:g} m;"
                        " expected a start within the limit (the run would end at once)",
                        source)
    L = vessel_mod.from_spec(spec.vessel.model_copy(update={"uncertainty": ()})).length
    speed = max(abs(i0.u), abs(i0.v), abs(i0.r * L))
    if not speed <= sim.max_speed:
        raise SpecError("simulation.initial", f"the initial speed max(|u|, |v|, |r| L) = "
                        f"{speed:.6g} m/s is beyond simulation.max_speed = {sim.max_speed:g} "
                        "m/s; expected a start within the limit", source)


TAU_MAX_RTOL = 1e-6
"""Relative difference between ``vessel.tau_max`` and the thrusters' capacity accepted."""


def check_tau_max(spec: Spec, source: str | None = None) -> None:
    """With thrusters and ``simulation.allocation`` on, ``vessel.tau_max`` must be the
    thrusters' capacity (issue 17, D12).

    The allocator gives each thruster up to its own limit, so a lower ``tau_max`` would not
    be enforced (the design normalizes by it, the plant would receive more) and a higher
    one cannot be delivered. Refused, naming both keys; ``simulation.allocation: false``
    clips ``tau_cmd`` to ``tau_max`` per DOF and is the way to ask for a lower capacity.
    """
    v = spec.vessel
    if v.tau_max is None or not spec.simulation.allocation:
        return
    if v.model == "custom" and v.thrusters is None:
        return
    cap = vessel_mod.from_spec(v.model_copy(update={"tau_max": None, "uncertainty": ()}))
    cap_tau = cap.tau_max
    given = np.asarray(v.tau_max, float)
    if np.any(np.abs(given - cap_tau) > TAU_MAX_RTOL * cap_tau):
        fmt = ", ".join(f"{x:.6g}" for x in cap_tau)
        raise SpecError("vessel.tau_max", f"got {list(v.tau_max)}, but the thrusters' "
                        f"capacity is [{fmt}] and simulation.allocation is on: the "
                        "allocator enforces the thrusters' limits, not tau_max; omit "
                        "tau_max, or set simulation.allocation: false (tau_cmd is then "
                        "clipped to tau_max)", source)


def build_path(p: PathSpec, source: str | None = None) -> Path:
    """The path of a spec's ``path`` section; geometry that cannot be built is a SpecError."""
    if p.type != "waypoints":
        return paths_mod.from_spec(p)
    try:
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            return paths_mod.from_spec(p)
    except FloatingPointError:
        raise SpecError("path", "waypoints or turn_radius too large to build the path "
                                "(floating-point overflow)", source) from None
    except ValueError as exc:
        raise SpecError("path", str(exc), source) from None


def build_vessel(spec: Spec, source: str | None = None) -> Vessel:
    """The controller's vessel, with ``M(q)`` checked on the box and at the plant's ``q``."""
    try:
        ves = vessel_mod.from_spec(spec.vessel)
    except np.linalg.LinAlgError:  # M(q) singular at the nominal q: the box cannot be PD
        raise SpecError("vessel.uncertainty", "M(q) is singular at the nominal q; expected "
                        "an inertia matrix on the whole box (shrink the range or M_coef)",
                        source) from None
    if not ves.inertia_uncertain:
        return ves
    for corner in itertools.product(*ves.q_range):
        if not _positive_definite(ves.M_at(np.array([[0.0, *corner]]))[0]):
            at = ", ".join(f"{v:g}" for v in corner)
            raise SpecError("vessel.uncertainty",
                            f"M(q) is not positive definite at the corner q = ({at}); "
                            "expected an inertia matrix on the whole box (shrink the range "
                            "or M_coef)", source)
    q = spec.simulation.plant.q
    if q is not None and not _positive_definite(ves.M_at(np.array([[0.0, *q]]))[0]):
        raise SpecError("simulation.plant.q", f"M(q) is not positive definite at q = "
                        f"{list(q)}; expected values where the inertia is physical", source)
    return ves


def _positive_definite(M: np.ndarray) -> bool:
    """``M`` symmetric positive definite, judged on ``M / max|M|`` (scale-free)."""
    return bool(np.linalg.eigvalsh(M / np.abs(M).max()).min() > PD_TOL)
