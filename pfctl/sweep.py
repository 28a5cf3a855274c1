"""Batch studies: grids and Monte Carlo over any spec field, run resumably in parallel.

A *study* (YAML) names a base spec and varies it::

    base: paper_circle.yaml            # relative to the study file
    set:                               # fixed overrides for every scenario
      simulation.plant.model: truth
    grid:                              # cartesian product, axes in this order
      guidance.K2: [0.02, 0.04]
      simulation.initial.x: {start: -700.0, stop: -500.0, num: 3}
    monte_carlo:                       # crossed with the grid: the same samples at
      samples: 100                     # every grid point
      seed: 1
      parameters:
        simulation.plant.D_scale[1]: {dist: uniform, low: 0.8, high: 1.2}
        simulation.plant.current.direction_deg: {dist: uniform, low: 0.0, high: 360.0}
    compare: simulation.controller     # a grid axis whose distributions are compared

Keys are dotted paths of spec fields, with ``[i]`` for a component of a tuple field and
``_deg`` on an angle field to give degrees. Each scenario is designed (cached: scenarios
that share the vessel, path, guidance and design sections share one
``DIR/designs/<hash>.h5``), simulated (batched over scenarios, :mod:`pfctl.batch`) and
verified (:func:`pfctl.verify.verify_run`), and becomes one row of ``DIR/table.csv`` and
``DIR/table.h5``. Finished scenarios are kept as ``DIR/scenarios/<hash>.json`` as they
finish, keyed by the hash of the scenario's whole spec (and of the pfctl source, so that
changed code is never served stale results): a rerun does only what is missing.
A scenario that fails (infeasible design, divergence, an invalid sampled spec) is a row
with its reason.

Engines: a local process pool (default: all cores), or an existing Dask distributed
cluster (``scheduler="tcp://host:port"``) running the same tasks. The batching is fixed by
the study (``batch_size``), not by the engine, so both give the same table.

The study models are strict and frozen like :mod:`pfctl.spec`; expansion is pure; the I/O
is in :func:`run_study` and the writers below.
"""

from __future__ import annotations

import copy
import csv
import functools
import hashlib
import io
import json
import math
import os
import re
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError,
                      model_validator)

from . import __version__
from .errors import InfeasibleError, InputError, SpecError
from .io.yamlspec import check_model
from .spec import Spec

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]

SCENARIO_FORMAT = "pfctl-sweep-scenario/1"
TABLE_FORMAT = "pfctl-sweep-table/1"
DESIGN_SECTIONS = ("vessel", "path", "guidance", "design")
"""The part of a spec a design depends on (the design cache key)."""

METRICS = ("final_abs_y1", "rms_y1", "settling_time_5m", "settling_time_1m",
           "peak_force_over_capacity", "time_saturated", "v1dot_margin")
"""Numeric result columns: final and RMS |y1| [m], settling times to 5 m and 1 m [s] (NaN:
never), peak |tau|/capacity [-], time with a thruster at its limit [s], worst normalized
V1dot margin at unsaturated samples, ``-max V1dot / max |V1dot|`` [-] (NaN without V1)."""

RESULT_COLUMNS = ("status", "reason", *METRICS, "v1_check", "verify_status", "t_end",
                  "nfev")


# =========================================================================== study spec
class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False,
                              use_attribute_docstrings=True)


class GridRange(_Frozen):
    """Values ``start .. stop`` (inclusive): ``num`` points, or every ``step``."""

    start: FiniteFloat
    stop: FiniteFloat
    num: Annotated[int, Field(ge=1, le=100_000)] | None = None
    """Number of points (``linspace``); give either num or step."""
    step: PosFloat | None = None
    """Spacing [units of the field]; the last point is the largest <= stop."""
    spacing: Literal["linear", "log"] = "linear"
    """``log``: geometric spacing (needs num and positive start, stop)."""

    @model_validator(mode="after")
    def _one(self):
        if (self.num is None) == (self.step is None):
            raise ValueError("give exactly one of num and step")
        if self.spacing == "log" and (self.num is None or self.start <= 0 or self.stop <= 0):
            raise ValueError("log spacing needs num and start, stop > 0")
        if self.step is not None and self.stop < self.start:
            raise ValueError("step needs start <= stop")
        if self.step is not None and (self.stop - self.start) / self.step > 100_000:
            raise ValueError("more than 100000 points")
        return self

    def values(self) -> list[float]:
        if self.num is not None:
            if self.spacing == "log":
                v = np.geomspace(self.start, self.stop, self.num)
            else:
                v = np.linspace(self.start, self.stop, self.num)
        else:
            n = int(math.floor((self.stop - self.start) / self.step * (1 + 1e-12) + 1e-9))
            v = self.start + self.step * np.arange(n + 1)
        return [float(x) for x in v]


class _Interval(_Frozen):
    """A distribution on ``[low, high]``: ``low < high`` is checked once, here."""

    @model_validator(mode="after")
    def _order(self):
        if not self.low < self.high:
            raise ValueError(f"low must be < high, got low={self.low}, high={self.high}")
        return self


class Uniform(_Interval):
    dist: Literal["uniform"]
    low: FiniteFloat
    high: FiniteFloat

    def sample(self, rng, n):
        return rng.uniform(self.low, self.high, n)


class Normal(_Frozen):
    dist: Literal["normal"]
    mean: FiniteFloat
    std: PosFloat

    def sample(self, rng, n):
        return rng.normal(self.mean, self.std, n)


class LogUniform(_Interval):
    dist: Literal["log_uniform"]
    low: PosFloat
    high: PosFloat

    def sample(self, rng, n):
        return np.exp(rng.uniform(np.log(self.low), np.log(self.high), n))


Distribution = Annotated[Union[Uniform, Normal, LogUniform], Field(discriminator="dist")]


class MonteCarlo(_Frozen):
    samples: Annotated[int, Field(ge=1, le=1_000_000)]
    """Number of random scenarios (at each grid point)."""
    seed: Annotated[int, Field(ge=0)]
    """Seed: the same seed gives the same samples (each parameter has its own stream)."""
    parameters: dict[str, Distribution]
    """Dotted spec path -> distribution (``uniform``, ``normal``, ``log_uniform``)."""

    @model_validator(mode="after")
    def _some(self):
        if not self.parameters:
            raise ValueError("parameters is empty")
        return self


class PlotSpec(_Frozen):
    metric: Literal[METRICS] = "rms_y1"  # type: ignore[valid-type]
    """Metric shown in the heatmap (two-axis grids) or line plot (one axis)."""


GridAxis = Annotated[
    Union[Annotated[tuple[Any, ...], Tag("list")], Annotated[GridRange, Tag("range")]],
    Discriminator(lambda v: "range" if isinstance(v, (dict, GridRange)) else "list")]
"""A grid axis: a list of values, or a range ``{start, stop, num | step}``."""

_TAGS = {"list", "range", "uniform", "normal", "log_uniform",
         "straight", "circle", "lawnmower", "waypoints"}
"""Union tags pydantic puts into error locations (not keys of the file)."""


class StudySpec(_Frozen):
    """A batch study of one base spec."""

    base: str
    """Path of the base spec YAML, relative to the study file."""
    description: str | None = None
    set: dict[str, Any] = {}
    """Overrides applied to every scenario: dotted path -> value."""
    grid: dict[str, GridAxis] = {}
    """Axes: dotted path -> list of values or a range; the scenarios are their product."""
    monte_carlo: MonteCarlo | None = None
    compare: str | None = None
    """A grid axis (e.g. ``simulation.controller``) whose values are compared in
    ``compare.png``."""
    batch_size: Annotated[int, Field(ge=1, le=100_000)] = 100
    """Scenarios integrated together in one task (a unit of parallel work and of loss on
    interruption)."""
    plots: PlotSpec = PlotSpec()

    @model_validator(mode="after")
    def _keys(self):
        for k, v in self.grid.items():
            if isinstance(v, tuple) and not v:
                raise ValueError(f"grid axis {k} has no values")
        mc = set(self.monte_carlo.parameters) if self.monte_carlo else set()
        for a, b, what in ((set(self.grid), mc, "grid and monte_carlo"),
                           (set(self.set), set(self.grid) | mc, "set and grid/monte_carlo")):
            both = a & b
            if both:
                raise ValueError(f"{', '.join(sorted(both))} given in both {what}")
        if self.compare is not None and self.compare not in self.grid:
            raise ValueError(f"compare: {self.compare} is not a grid axis")
        return self


# =========================================================================== paths
_KEY = re.compile(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)((?:\[\d+\])*)$")


@dataclass(frozen=True)
class FieldPath:
    """A dotted spec path: ``names`` into the spec mapping, then tuple ``indices``."""

    key: str
    names: tuple[str, ...]
    indices: tuple[int, ...]
    degrees: bool
    """The key ended in ``_deg``: values are degrees, stored as radians."""


def parse_path(key: str, base: dict, where: str) -> FieldPath:
    """Resolve ``key`` against the base spec mapping; SpecError naming ``where.key``."""
    m = _KEY.match(key) if isinstance(key, str) else None
    if not m:
        raise SpecError(f"{where}.{key}", "not a dotted spec path (e.g. guidance.K2 or "
                        "simulation.plant.D_scale[1])")
    names = m.group(1).split(".")
    indices = tuple(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    deg = False
    if names[-1].endswith("_deg") and not indices:
        names[-1] = names[-1][: -len("_deg")]
        deg = True
    node, done = base, []
    for name in names:
        if not isinstance(node, dict) or name not in node:
            have = ", ".join(sorted(node)) if isinstance(node, dict) else "no fields"
            prefix = ".".join(done) or "the spec"
            raise SpecError(f"{where}.{key}", f"no such field: {prefix} has {have}")
        node = node[name]
        done.append(name)
    for i in indices:
        if not isinstance(node, (tuple, list)):
            raise SpecError(f"{where}.{key}", f"{'.'.join(done)} is not a tuple "
                            f"(it is {node!r}); index only tuple fields")
        if i >= len(node):
            raise SpecError(f"{where}.{key}", f"index {i} out of range: "
                            f"{'.'.join(done)} has {len(node)} components")
        node = node[i]
    if deg and (names[-1] not in _angle_fields() or not isinstance(node, float)):
        raise SpecError(f"{where}.{key}", f"{'.'.join(names)} is not an angle field; "
                        f"_deg applies to {', '.join(_angle_fields())}")
    return FieldPath(key, tuple(names), indices, deg)


def _angle_fields() -> tuple[str, ...]:
    from .io import yamlspec

    return tuple(getattr(yamlspec, "_ANGLES", ("heading", "psi", "direction")))


def _current(data: dict, p: FieldPath):
    node = data
    for n in p.names:
        node = node[n]
    for i in p.indices:
        node = node[i]
    return node


def _assign(data: dict, p: FieldPath, value) -> None:
    """Set the field of ``p`` in ``data`` (nested dicts and tuples) in place."""
    if p.degrees:
        value = math.radians(value)
    parent = data
    for n in p.names[:-1]:
        parent = parent[n]
    last = p.names[-1]
    if not p.indices:
        old = parent[last]
        parent[last] = _coerce(value, old)
        return

    def put(node, idx, v):
        lst = list(node)
        if len(idx) == 1:
            lst[idx[0]] = _coerce(v, lst[idx[0]])
        else:
            lst[idx[0]] = put(lst[idx[0]], idx[1:], v)
        return tuple(lst)

    parent[last] = put(parent[last], p.indices, value)


def _coerce(value, old):
    """YAML/numpy values to what the strict spec accepts, guided by the base value."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, list):
        value = _tuplify(value)
    if isinstance(old, int) and not isinstance(old, bool) and isinstance(value, float) \
            and math.isfinite(value) and value == round(value):
        return int(round(value))
    return value


def _tuplify(obj):
    if isinstance(obj, dict):
        return {k: _tuplify(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return tuple(_tuplify(v) for v in obj)
    return obj


def _validation_text(exc: ValidationError) -> tuple[str, str]:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"] if not (isinstance(p, str) and p in _TAGS))
    msg = err["msg"]
    if err["type"] == "tuple_type" and len(err["loc"]) >= 2 and err["loc"][0] == "grid":
        return loc, (f"got {err.get('input')!r}; expected a list of values or a range "
                     "{start, stop, num or step}")
    if err["type"] == "value_error":
        msg = msg.removeprefix("Value error, ")
    elif err["type"] == "missing":
        msg = "missing required key"
    elif err["type"] == "extra_forbidden":
        msg = "unknown key"
    else:
        text = repr(err.get("input"))
        msg = f"got {text if len(text) < 60 else text[:57] + '...'}; expected: {msg}"
    return loc, msg


# =========================================================================== scenarios
def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=list)


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 of the source of the pfctl package: cached designs and scenario results are
    keyed by it too, so that a change of the code never reuses a stale result."""
    h = hashlib.sha256(__version__.encode())
    root = Path(__file__).resolve().parent
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def design_hash(spec: Spec) -> str:
    """Hash of the design-relevant part of a spec (vessel, path, guidance, design) and of
    the code."""
    d = spec.model_dump(mode="json")
    key = {k: d[k] for k in DESIGN_SECTIONS}
    return hashlib.sha256(canonical_json({"design": key, "code": code_fingerprint()})
                          .encode()).hexdigest()[:16]


def scenario_hash(spec_or_data) -> str:
    """Hash of a scenario's whole spec and of the code."""
    d = spec_or_data.model_dump(mode="json") if isinstance(spec_or_data, Spec) else spec_or_data
    return hashlib.sha256(canonical_json({"spec": d, "code": code_fingerprint()}).encode()
                          ).hexdigest()[:16]


@dataclass(frozen=True)
class Scenario:
    index: int
    values: dict
    """Column -> varied value (grid axes, Monte Carlo parameters and ``sample``)."""
    spec: Spec | None
    """None when the sampled values make an invalid spec (see ``invalid``)."""
    hash: str
    design: str
    """Design hash ('' when invalid)."""
    invalid: str | None = None


@dataclass(frozen=True)
class Study:
    spec: StudySpec
    source: Path
    text: str
    base: Spec
    base_path: Path

    @property
    def name(self) -> str:
        return self.source.stem


def load_study(path) -> Study:
    """Read and validate a study file and its base spec (SpecError / InputError); the
    keys and values it varies are checked by :func:`expand`."""
    from .io import yamlspec

    path = Path(path)
    text = yamlspec.read_spec_text(path)
    data = yamlspec.parse_yaml(text, str(path))
    if not isinstance(data, dict):
        raise SpecError("", "expected a mapping with base and grid and/or monte_carlo",
                        str(path))
    try:
        st = StudySpec.model_validate(_tuplify(data))
    except ValidationError as exc:
        loc, msg = _validation_text(exc)
        raise SpecError(loc, msg, str(path)) from None
    base_path = (path.parent / st.base)
    if not base_path.is_file():
        raise SpecError("base", f"{base_path}: no such spec file", str(path))
    base, _ = yamlspec.load_spec(base_path)
    return Study(st, path, text, base, base_path)


def _mc_samples(mc: MonteCarlo) -> dict[str, np.ndarray]:
    out = {}
    for key, dist in mc.parameters.items():
        ss = np.random.SeedSequence(mc.seed, spawn_key=(zlib.crc32(key.encode()),))
        out[key] = dist.sample(np.random.default_rng(ss), mc.samples)
    return out


def expand(study: Study) -> list[Scenario]:
    """All scenarios of a study, in order: grid points (first axis slowest), and at each
    grid point the Monte Carlo samples. Invalid fixed or grid values raise SpecError;
    an invalid Monte Carlo sample is a scenario marked invalid."""
    import itertools

    st, src = study.spec, str(study.source)
    base = study.base.model_dump()
    try:
        sets = [(parse_path(k, base, "set"), v) for k, v in st.set.items()]
        axes = []
        for k, v in st.grid.items():
            vals = v.values() if isinstance(v, GridRange) else list(v)
            if len({canonical_json(x) for x in vals}) != len(vals):
                raise SpecError(f"grid.{k}", "duplicate values")
            axes.append((parse_path(k, base, "grid"), vals))
        mc = []
        if st.monte_carlo is not None:
            for k in st.monte_carlo.parameters:
                p = parse_path(k, base, "monte_carlo.parameters")
                cur = _current(base, p)
                if isinstance(cur, bool) or not isinstance(cur, (int, float)):
                    raise SpecError(f"monte_carlo.parameters.{k}",
                                    f"not a numeric field (its value is {cur!r})")
                mc.append(p)
    except SpecError as exc:
        raise SpecError(exc.path, _bare(exc), src) from None
    seen_fields: dict = {}
    for p in [q for q, _ in sets] + [q for q, _ in axes] + mc:
        f = (p.names, p.indices)
        if f in seen_fields:
            raise SpecError(p.key, f"the same field as {seen_fields[f]}", src)
        seen_fields[f] = p.key
    fixed = copy.deepcopy(base)
    for p, v in sets:
        _assign(fixed, p, v)
    if sets:
        _validate(fixed, "set", src, {p.key: v for p, v in sets})
    samples = _mc_samples(st.monte_carlo) if st.monte_carlo is not None else {}
    n_mc = st.monte_carlo.samples if st.monte_carlo is not None else 0
    out: list[Scenario] = []
    points = list(itertools.product(*[vals for _, vals in axes])) if axes else [()]
    for point in points:
        data_g = copy.deepcopy(fixed)
        values = {}
        for (p, _), v in zip(axes, point):
            _assign(data_g, p, v)
            values[p.key] = v
        if not mc:
            spec = _validate(data_g, "grid", src, values)
            out.append(Scenario(len(out), values, spec, scenario_hash(spec), design_hash(spec)))
            continue
        for i in range(n_mc):
            data = copy.deepcopy(data_g)
            vals = dict(values, sample=i)
            for p in mc:
                v = float(samples[p.key][i])
                _assign(data, p, v)
                vals[p.key] = v
            try:
                spec = Spec.model_validate(data)
                check_model(spec)
            except ValidationError as exc:
                loc, msg = _validation_text(exc)
                out.append(Scenario(len(out), vals, None,
                                    scenario_hash(json.loads(canonical_json(data))), "",
                                    invalid=f"{loc}: {msg}"))
                continue
            except SpecError as exc:
                out.append(Scenario(len(out), vals, None,
                                    scenario_hash(json.loads(canonical_json(data))), "",
                                    invalid=f"{exc.path}: {exc.message}"))
                continue
            out.append(Scenario(len(out), vals, spec, scenario_hash(spec), design_hash(spec)))
    seen = {}
    for sc in out:
        if sc.hash in seen:
            raise SpecError("grid", f"scenarios {seen[sc.hash]} and {sc.index} are the same "
                            f"spec ({_describe(sc.values)})", src)
        seen[sc.hash] = sc.index
    return out


def _bare(exc: SpecError) -> str:
    """The message of a SpecError without its source and key prefix."""
    msg = getattr(exc, "message", None)
    if msg is None:
        msg = str(exc)
        for pre in (f"{exc.source}: " if exc.source else "", f"{exc.path}: " if exc.path else ""):
            msg = msg.removeprefix(pre)
    return msg


def _describe(values: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in values.items()) or "base spec"


def _validate(data: dict, where: str, src: str, values: dict) -> Spec:
    try:
        spec = Spec.model_validate(data)
        check_model(spec)
        return spec
    except ValidationError as exc:
        loc, msg = _validation_text(exc)
        raise SpecError(where, f"{_describe(values)} gives an invalid spec: {loc}: {msg}",
                        src) from None
    except SpecError as exc:
        raise SpecError(where, f"{_describe(values)} gives an invalid spec: {exc.path}: "
                        f"{exc.message}", src) from None


def spec_yaml(spec: Spec) -> str:
    """The spec as YAML text that :func:`pfctl.io.yamlspec.parse_spec_text` reads back."""
    import yaml

    return yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False)


# =========================================================================== tasks
def design_task(spec: Spec):
    """Synthesize one design: ``(Design, None)`` or ``(None, (status, reason))``."""
    from .design.synthesis import synthesize

    try:
        return synthesize(spec), None
    except InfeasibleError as exc:
        return None, ("infeasible", str(exc))
    except Exception as exc:  # a failed design is a row, not a crash of the study
        return None, ("error", f"design: {type(exc).__name__}: {exc}")


def _coarse(spec: Spec) -> Spec:
    """The spec with the cheapest verify grid: the trajectory checks only need the grid
    for ``min lambda(Q)`` and ``max |P F|`` over the parameter box, and ``F`` is affine
    in ``p`` (and in every ``q`` when none enters ``M``), so they are attained at the ends
    of ``p``, which every grid holds. With ``q`` in ``M`` the interior ``q`` values
    (``verify.q_points``) are kept."""
    v = spec.verify.model_copy(update={"grid_points": 2, "samples": 10})
    return spec.model_copy(update={"verify": v})


def scenario_metrics(spec: Spec, design, traj, design_checks) -> dict:
    """The result columns of one simulated scenario, from :func:`verify_run`.

    ``design_checks``: the run-independent checks of :func:`verify_run` for this design
    and spec at full resolution (computed once per design); the trajectory checks come
    from ``verify_run`` on the in-memory results.
    """
    from .verify import overall, verify_run

    checks = verify_run(_coarse(spec), design, traj.data, traj.attrs)
    names = {c.name for c in design_checks}
    checks = list(design_checks) + [c for c in checks if c.name not in names]
    by = {c.name: c for c in checks}
    perf = by["performance"].detail
    v1 = by.get("V1 along trajectory")
    data = traj.data
    ok = ~np.asarray(data["saturated"], bool)
    V1dot = np.asarray(data["V1dot"], float)[ok]
    margin = None
    if V1dot.size and np.all(np.isfinite(V1dot)):
        scale = float(np.max(np.abs(V1dot)))
        margin = float(-np.max(V1dot) / scale) if scale > 0 else 0.0
    return dict(status=traj.attrs["status"], reason=traj.attrs["message"],
                final_abs_y1=perf["final_abs_y1"], rms_y1=perf["rms_y1"],
                settling_time_5m=perf["settling_time_5m"],
                settling_time_1m=perf["settling_time_1m"],
                peak_force_over_capacity=perf["peak_force_over_capacity"],
                time_saturated=perf["time_saturated"], v1dot_margin=margin,
                v1_check=v1.status if v1 is not None else None,
                verify_status=overall(checks), t_end=float(data["t"][-1]) if len(data["t"])
                else 0.0, nfev=int(traj.attrs.get("integrator_nfev", 0)))


def failure_metrics(status: str, reason: str) -> dict:
    out = {k: None for k in RESULT_COLUMNS}
    out.update(status=status, reason=reason, verify_status="not run")
    return out


def chunk_task(specs: list[Spec], design) -> list[dict]:
    """Simulate (batched) and verify scenarios that share ``design``; one result per spec.

    A failure of the batch falls back to one scenario at a time, so that one bad scenario
    is one failed row.
    """
    from .batch import simulate_batch
    from .simulate import simulate
    from .verify import verify_run

    memo: dict[str, list] = {}

    def dchecks(spec):
        key = canonical_json([spec.model_dump(mode="json")[k] for k in
                              ("guidance", "verify", "vessel", "path")])
        if key not in memo:
            memo[key] = verify_run(spec, design)
        return memo[key]

    try:
        trajs = simulate_batch(specs, design)
    except Exception:  # noqa: BLE001 - isolate the culprit below
        trajs = []
        for s in specs:
            try:
                trajs.append(simulate(s, design))
            except Exception as exc:  # noqa: BLE001
                trajs.append(exc)
    out = []
    for s, tr in zip(specs, trajs):
        if isinstance(tr, Exception):
            out.append(failure_metrics("error", f"simulate: {type(tr).__name__}: {tr}"))
            continue
        try:
            out.append(scenario_metrics(s, design, tr, dchecks(s)))
        except Exception as exc:  # noqa: BLE001
            out.append(failure_metrics("error", f"verify: {type(exc).__name__}: {exc}"))
    return out


# =========================================================================== engines
class _Inline:
    """Run each task at submission, in this process (``workers=1``)."""

    capacity = 1

    def submit(self, fn, *args):
        from concurrent.futures import Future

        fut = Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future
            if isinstance(exc, KeyboardInterrupt):
                raise
            fut.set_exception(exc)
        return fut

    def wait_any(self, futures):
        return set(futures), set()

    def close(self, cancel=False):
        pass


BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Set to 1 for the workers (unless set): the numerics are many small operations, and BLAS
threads spinning in several processes halve the throughput (measured)."""


class _Pool:
    """A local process pool (spawned workers with single-threaded BLAS)."""

    def __init__(self, workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.saved = {v: os.environ.get(v) for v in BLAS_THREAD_VARS}
        for v in BLAS_THREAD_VARS:  # inherited by the workers spawned during the run
            os.environ.setdefault(v, "1")
        self.ex = ProcessPoolExecutor(max_workers=workers,
                                      mp_context=multiprocessing.get_context("spawn"))
        self.capacity = 2 * workers

    def submit(self, fn, *args):
        return self.ex.submit(fn, *args)

    def wait_any(self, futures):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, pending = wait(futures, return_when=FIRST_COMPLETED)
        return done, pending

    def close(self, cancel=False):
        if cancel:  # interrupted: stop the workers this pool started (queued tasks too)
            procs = list((getattr(self.ex, "_processes", None) or {}).values())
            for p in procs:
                if p.is_alive():
                    p.terminate()
            for p in procs:
                p.join(timeout=10)
        self.ex.shutdown(wait=True, cancel_futures=cancel)
        for v, old in self.saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def _probe(address: str) -> None:
    """Fail fast (one line) when nothing listens at a ``tcp://host:port`` address."""
    import socket
    from urllib.parse import urlsplit

    u = urlsplit(address if "://" in address else f"tcp://{address}")
    if u.scheme not in ("tcp", "tls") or not u.hostname or not u.port:
        raise InputError(f"--scheduler {address}: expected tcp://host:port")
    try:
        socket.create_connection((u.hostname, u.port), timeout=5).close()
    except OSError as exc:
        raise InputError(f"cannot connect to the Dask scheduler at {address} "
                         f"({exc.strerror or exc})") from None


class _Dask:
    """An existing Dask distributed cluster."""

    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError:
            raise InputError("--scheduler needs dask[distributed] "
                             "(pip install 'pfctl[sweep]')") from None
        _probe(address)
        try:
            self.client = Client(address, timeout="30s")
        except Exception as exc:  # noqa: BLE001 - any connection failure is one line
            raise InputError(f"cannot connect to the Dask scheduler at {address} "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})"
                             ) from None
        threads = sum(self.client.nthreads().values()) or 1
        self.capacity = 2 * threads

    def submit(self, fn, *args):
        return self.client.submit(fn, *args, pure=False)

    def wait_any(self, futures):
        from distributed import wait

        res = wait(list(futures), return_when="FIRST_COMPLETED")
        return set(res.done), set(res.not_done)

    def close(self, cancel=False):
        self.client.close()


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class Progress:
    """One stderr line: done/total, scenarios per second and ETA (TTY only)."""

    def __init__(self, total: int, done: int, enabled: bool, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = enabled and getattr(self.stream, "isatty", lambda: False)()
        self.total, self.done, self.start_done = total, done, done
        self.t0 = time.perf_counter()
        self.shown = False

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        new = self.done - self.start_done
        rate = new / el if el > 0 else 0.0
        left = self.total - self.done
        eta = "0 s" if left <= 0 else (f"{left / rate:.0f} s" if rate > 0 else "?")
        width = 30
        fill = int(width * self.done / max(self.total, 1))
        self.stream.write(f"\rsweep [{'#' * fill}{'.' * (width - fill)}] {self.done}/"
                          f"{self.total}  {rate:.1f} scenarios/s  ETA {eta}   ")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


# =========================================================================== execution
def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _load_done(out: Path, scenarios: list[Scenario]) -> dict[str, dict]:
    done = {}
    for sc in scenarios:
        d = _read_json(out / "scenarios" / f"{sc.hash}.json")
        if isinstance(d, dict) and d.get("format") == SCENARIO_FORMAT \
                and d.get("scenario") == sc.hash and isinstance(d.get("result"), dict):
            done[sc.hash] = d["result"]
    return done


def _json_value(v):
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _store(out: Path, sc: Scenario, result: dict) -> None:
    from .io.hdf5 import write_text_atomic

    rec = {"format": SCENARIO_FORMAT, "scenario": sc.hash, "index": sc.index,
           "design": sc.design, "values": {k: _json_value(v) for k, v in sc.values.items()},
           "result": {k: _json_value(v) for k, v in result.items()},
           "pfctl_version": __version__}
    write_text_atomic(out / "scenarios" / f"{sc.hash}.json",
                      json.dumps(rec, indent=1, default=list))


def _cached_design(out: Path, dh: str):
    """``(Design, None)``, ``(None, failure)`` or None when not cached (or unreadable)."""
    from .io import hdf5
    from .io.yamlspec import parse_spec_text

    h5 = out / "designs" / f"{dh}.h5"
    if h5.exists():
        try:
            d, text = hdf5.read_design(h5)
            if design_hash(parse_spec_text(text)) == dh:
                return d, None
        except InputError:
            pass
    fail = _read_json(out / "designs" / f"{dh}.failed.json")
    if isinstance(fail, dict) and fail.get("design") == dh:
        return None, (fail.get("status", "infeasible"), fail.get("reason", ""))
    return None


def _store_design(out: Path, dh: str, spec: Spec, design, failure):
    from .io import hdf5

    if design is not None:
        target = out / "designs" / f"{dh}.h5"
        hdf5.write_design(target, design, spec_yaml(spec))
        d, _ = hdf5.read_design(target)  # every scenario uses the design as stored
        return d
    hdf5.write_text_atomic(out / "designs" / f"{dh}.failed.json", json.dumps(
        {"design": dh, "status": failure[0], "reason": failure[1]}, indent=1))
    return None


def run_study(study_path, out=None, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True) -> dict:
    """``pfctl sweep``: run (or resume) a study; write the table and plots.

    Returns a summary: counts, wall time, the files written.
    """
    from .workflows import RESULTS, _check_writable

    t0 = time.perf_counter()
    study = load_study(study_path)
    scenarios = expand(study)
    out = Path(out) if out else RESULTS / study.name
    _check_writable(out)
    done = _load_done(out, scenarios)
    todo = [sc for sc in scenarios if sc.hash not in done]
    n_cached = len(scenarios) - len(todo)
    bar = Progress(len(scenarios), n_cached, progress)
    bar.update(0)
    counts = {"designs": 0, "designs_cached": 0}
    new = 0

    def finish(sc: Scenario, result: dict):
        nonlocal new
        _store(out, sc, result)
        done[sc.hash] = result
        new += 1

    # invalid samples need no work
    for sc in [s for s in todo if s.invalid is not None]:
        finish(sc, failure_metrics("invalid", sc.invalid))
        bar.update(1)
    todo = [s for s in todo if s.invalid is None]

    # chunks: fixed by the study (design, batch compatibility, batch_size), filtered to todo
    from .batch import batch_key

    todo_set = {s.hash for s in todo}
    groups: dict[tuple, list[Scenario]] = {}
    for sc in scenarios:
        if sc.invalid is None:
            groups.setdefault((sc.design, batch_key(sc.spec)), []).append(sc)
    bs = study.spec.batch_size
    chunks = []
    for (dh, _), scs in groups.items():
        for i in range(0, len(scs), bs):
            part = [s for s in scs[i:i + bs] if s.hash in todo_set]
            if part:
                chunks.append((dh, part))
    need = list(dict.fromkeys(dh for dh, _ in chunks))

    if scheduler:
        engine = _Dask(scheduler)
    else:
        nw = workers or default_workers()
        engine = _Inline() if nw <= 1 else _Pool(nw)
    designs: dict[str, Any] = {}
    waiting: dict[str, list] = {}
    for dh, part in chunks:
        waiting.setdefault(dh, []).append(part)
    queue: list = []  # chunks whose design is ready, not yet submitted
    pending_designs: list = []
    inflight: dict[Any, tuple] = {}

    def design_ready(dh, d, failure):
        designs[dh] = d
        parts = waiting.pop(dh, [])
        if d is not None:
            queue.extend((dh, part) for part in parts)
            return
        for part in parts:
            for sc in part:
                finish(sc, failure_metrics(*failure))
            bar.update(len(part))

    try:
        for dh in need:
            c = _cached_design(out, dh)
            if c is None:
                pending_designs.append((dh, waiting[dh][0][0].spec))
            else:
                counts["designs_cached"] += 1
                design_ready(dh, *c)
        while pending_designs or queue or inflight:
            while (pending_designs or queue) and len(inflight) < engine.capacity:
                if queue:
                    dh, part = queue.pop(0)
                    fut = engine.submit(chunk_task, [s.spec for s in part], designs[dh])
                    inflight[fut] = ("chunk", dh, part)
                else:
                    dh, spec0 = pending_designs.pop(0)
                    fut = engine.submit(design_task, spec0)
                    inflight[fut] = ("design", dh, spec0)
            fin, _ = engine.wait_any(set(inflight))
            for fut in fin:
                kind, dh, what = inflight.pop(fut)
                res = fut.result()
                if kind == "design":
                    d, failure = res
                    counts["designs"] += 1
                    design_ready(dh, _store_design(out, dh, what, d, failure), failure)
                else:
                    for sc, result in zip(what, res):
                        finish(sc, result)
                    bar.update(len(what))
    except BaseException:
        bar.close()
        for fut in inflight:
            fut.cancel()
        engine.close(cancel=True)
        raise
    engine.close()
    bar.close()
    rows = table_rows(study, scenarios, done)
    files = write_table(out, study, rows)
    files += write_plots(out, study, rows)
    status = {}
    for r in rows:
        status[r["status"]] = status.get(r["status"], 0) + 1
    wall = time.perf_counter() - t0
    return {"study": str(study.source), "out": str(out), "scenarios": len(scenarios),
            "run": new, "already_done": n_cached, "status_counts": status,
            "designs_solved": counts["designs"], "designs_cached": counts["designs_cached"],
            "wall_time": wall, "scenarios_per_second": new / wall if wall > 0 else 0.0,
            "files": [str(f) for f in files]}


# =========================================================================== table
def table_columns(study: Study) -> list[str]:
    cols = ["index", "scenario"]
    if study.spec.monte_carlo is not None:
        cols.append("sample")
    cols += list(study.spec.grid)
    if study.spec.monte_carlo is not None:
        cols += list(study.spec.monte_carlo.parameters)
    return cols + ["design", *RESULT_COLUMNS]


def table_rows(study: Study, scenarios: list[Scenario], results: dict) -> list[dict]:
    rows = []
    for sc in scenarios:
        r = {"index": sc.index, "scenario": sc.hash, "design": sc.design}
        r.update(sc.values)
        r.update(results[sc.hash])
        rows.append(r)
    return rows


def _column_kind(values) -> str:
    vals = [v for v in values if v is not None]
    if all(isinstance(v, bool) for v in vals) and vals:
        return "str"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return "int"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return "float"
    return "str"


def _text(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    if isinstance(v, (list, tuple)):
        return json.dumps(v)
    return str(v)


def write_table(out: Path, study: Study, rows: list[dict]) -> list[Path]:
    """``table.csv`` (one row per scenario; empty cell: none/never) and ``table.h5``
    (group ``/table``: one dataset per column, NaN for none; attribute ``columns``)."""
    import h5py

    from .io.hdf5 import atomic_path, write_text_atomic

    cols = table_columns(study)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_text(r.get(c)) for c in cols])
    write_text_atomic(out / "table.csv", buf.getvalue())
    target = out / "table.h5"
    with atomic_path(target) as tmp:
        with h5py.File(tmp, "w") as f:
            g = f.create_group("table")
            for c in cols:
                vals = [r.get(c) for r in rows]
                kind = _column_kind(vals)
                if kind == "int" and None not in vals:
                    g.create_dataset(c, data=np.array(vals, dtype=np.int64))
                elif kind in ("int", "float"):
                    g.create_dataset(c, data=np.array(
                        [np.nan if v is None else float(v) for v in vals], float))
                else:
                    g.create_dataset(c, data=[_text(v) for v in vals],
                                     dtype=h5py.string_dtype())
            g.attrs["format"] = TABLE_FORMAT
            g.attrs["columns"] = json.dumps(cols)
            g.attrs["study_yaml"] = study.text
            g.attrs["base_spec"] = str(study.base_path)
            g.attrs["pfctl_version"] = __version__
    return [out / "table.csv", target]


def read_table(path) -> dict[str, np.ndarray]:
    """``table.h5`` back as columns (strings decoded)."""
    import h5py

    with h5py.File(path, "r") as f:
        g = f["table"]
        cols = json.loads(g.attrs["columns"])
        out = {}
        for c in cols:
            a = g[c][()]
            if a.dtype.kind in "OS":
                a = np.array([x.decode() if isinstance(x, bytes) else x for x in a], object)
            out[c] = a
    return out


# =========================================================================== plots
def _save(fig, target: Path):
    from .io.hdf5 import atomic_path

    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=110, format="png")


def _num(rows, key):
    return np.array([np.nan if r.get(key) is None else float(r[key]) for r in rows], float)


def _bins(x, n=30):
    x = x[np.isfinite(x) & (x > 0)]
    if x.size == 0:
        return n, False
    lo, hi = x.min(), x.max()
    if hi > 100 * lo:
        return np.geomspace(lo, hi * 1.0001, n + 1), True
    return n, False


def write_plots(out: Path, study: Study, rows: list[dict]) -> list[Path]:
    """Summary figures: heatmap (two-axis grid), line plot (one axis), histograms and an
    empirical CDF of the cross-track error (Monte Carlo), compare.png (``compare``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    st = study.spec
    written = []
    axes = [k for k, v in st.grid.items()
            if len(v.values() if isinstance(v, GridRange) else v) > 1]
    metric = st.plots.metric
    if st.monte_carlo is None and len(axes) == 2:
        a, b = axes
        va = list(dict.fromkeys(_text(r[a]) for r in rows))
        vb = list(dict.fromkeys(_text(r[b]) for r in rows))
        Z = np.full((len(va), len(vb)), np.nan)
        S = [["" for _ in vb] for _ in va]
        for r in rows:
            i, j = va.index(_text(r[a])), vb.index(_text(r[b]))
            v = r.get(metric)
            Z[i, j] = np.nan if v is None else v
            S[i][j] = r["status"]
        fig, ax = plt.subplots(figsize=(1.6 * len(vb) + 3, 1.1 * len(va) + 2.5))
        im = ax.imshow(np.ma.masked_invalid(Z), cmap="viridis", aspect="auto")
        for i in range(len(va)):
            for j in range(len(vb)):
                ok = np.isfinite(Z[i, j])
                light = ok and im.norm(Z[i, j]) > 0.6
                ax.text(j, i, f"{Z[i, j]:.3g}" if ok else S[i][j], ha="center",
                        va="center", color="k" if light or not ok else "w", fontsize=8)
        ax.set_xticks(range(len(vb)), vb)
        ax.set_yticks(range(len(va)), va)
        ax.set_xlabel(b)
        ax.set_ylabel(a)
        fig.colorbar(im, ax=ax, label=metric)
        ax.set_title(f"{study.name}: {metric}")
        fig.tight_layout()
        _save(fig, out / "heatmap.png")
        plt.close(fig)
        written.append(out / "heatmap.png")
    elif st.monte_carlo is None and len(axes) == 1:
        a = axes[0]
        x = [r[a] for r in rows]
        y = _num(rows, metric)
        fig, ax = plt.subplots(figsize=(7, 4))
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
            ax.plot(x, y, "o-")
        else:
            ax.bar([_text(v) for v in x], y)
        ax.set_xlabel(a)
        ax.set_ylabel(metric)
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{study.name}: {metric}")
        fig.tight_layout()
        _save(fig, out / "sweep.png")
        plt.close(fig)
        written.append(out / "sweep.png")
    if st.monte_carlo is not None:
        labels, groups = _groups(rows, [k for k in st.grid])
        fig, axs = plt.subplots(2, 2, figsize=(10, 7))
        for ax, (key, name) in zip(axs.flat, [
                ("final_abs_y1", "final |y1| [m]"), ("rms_y1", "RMS |y1| [m]"),
                ("peak_force_over_capacity", "peak |tau| / capacity [-]"),
                ("settling_time_5m", "settling time to 5 m [s]")]):
            allx = _num(rows, key)
            bins, logx = _bins(allx)
            for lab, g in zip(labels, groups):
                x = _num(g, key)
                x = x[np.isfinite(x)]
                if x.size:
                    ax.hist(x, bins=bins, histtype="step", lw=1.5, label=lab or None)
            if logx:
                ax.set_xscale("log")
            ax.set_xlabel(name)
            ax.set_ylabel("scenarios")
            ax.grid(True, alpha=0.3)
        if any(labels):
            axs[0, 0].legend(fontsize=8)
        fig.suptitle(f"{study.name}: {len(rows)} scenarios")
        fig.tight_layout()
        _save(fig, out / "histograms.png")
        plt.close(fig)
        written.append(out / "histograms.png")

        fig, axs = plt.subplots(1, 2, figsize=(11, 4.5))
        for ax, (key, name) in zip(axs, [("final_abs_y1", "final |y1| [m]"),
                                         ("rms_y1", "RMS |y1| [m]")]):
            for lab, g in zip(labels, groups):
                _ecdf(ax, _num(g, key), lab)
            ax.set_xlabel(name)
            ax.set_ylabel("fraction of scenarios <= x")
            ax.grid(True, which="both", alpha=0.3)
            if any(labels):
                ax.legend(fontsize=8)
        fig.suptitle(f"{study.name}: empirical CDF of the cross-track error")
        fig.tight_layout()
        _save(fig, out / "ecdf.png")
        plt.close(fig)
        written.append(out / "ecdf.png")
    if st.compare is not None:
        labels, groups = _groups(rows, [st.compare])
        fig, axs = plt.subplots(1, 3, figsize=(15, 4.5))
        for ax, (key, name) in zip(axs[:2], [("final_abs_y1", "final |y1| [m]"),
                                             ("rms_y1", "RMS |y1| [m]")]):
            data = [_num(g, key) for g in groups]
            data = [d[np.isfinite(d)] for d in data]
            ax.boxplot([d if d.size else [np.nan] for d in data], showfliers=True)
            ax.set_xticks(range(1, len(labels) + 1), labels)
            if all(d.size and d.min() > 0 for d in data) and \
                    max(d.max() for d in data) > 100 * min(d.min() for d in data):
                ax.set_yscale("log")
            ax.set_ylabel(name)
            ax.set_title(f"{name} by {st.compare}")
            ax.grid(True, which="both", alpha=0.3)
        for lab, g in zip(labels, groups):
            _ecdf(axs[2], _num(g, "rms_y1"), lab)
        axs[2].set_xlabel("RMS |y1| [m]")
        axs[2].set_ylabel("fraction of scenarios <= x")
        axs[2].grid(True, which="both", alpha=0.3)
        axs[2].legend(fontsize=8)
        fig.suptitle(f"{study.name}: cross-track error, {len(rows)} scenarios")
        fig.tight_layout()
        _save(fig, out / "compare.png")
        plt.close(fig)
        written.append(out / "compare.png")
    return written


def _groups(rows, keys):
    labels, groups = [], []
    for r in rows:
        lab = ", ".join(_text(r[k]) for k in keys)
        if lab not in labels:
            labels.append(lab)
            groups.append([])
        groups[labels.index(lab)].append(r)
    return labels, groups


def _ecdf(ax, x, label):
    n = x.size
    x = np.sort(x[np.isfinite(x)])
    if x.size == 0:
        return
    y = np.arange(1, x.size + 1) / n
    ax.step(x, y, where="post", label=f"{label} (n={n})" if label else f"n={n}")
    if x.min() > 0 and x.max() > 100 * x.min():
        ax.set_xscale("log")


# =========================================================================== benchmark
def benchmark(n: int = 16, study=None) -> dict:
    """Scenarios per second of the batched engine and of a one-at-a-time loop of
    :func:`pfctl.simulate.simulate` on the same ``n`` scenarios (the first ``n`` of
    ``configs/sweep_mc.yaml``), in one process; and their ratio and agreement.

    Both sides simulate and record every signal (no verification, no files).
    """
    from .batch import simulate_batch
    from .design.synthesis import synthesize
    from .simulate import simulate

    study = study or Path(__file__).resolve().parents[1] / "configs" / "sweep_mc.yaml"
    st = load_study(study)
    scs = [s for s in expand(st) if s.spec is not None][:n]
    specs = [s.spec for s in scs]
    design = synthesize(specs[0])
    simulate_batch(specs[:2], design)  # warm-up (imports, caches)
    t0 = time.perf_counter()
    batched = simulate_batch(specs, design)
    tb = time.perf_counter() - t0
    t0 = time.perf_counter()
    serial = [simulate(s, design) for s in specs]
    ts = time.perf_counter() - t0
    dy = max(abs(float(a["errors"][-1, 1]) - float(b["errors"][-1, 1]))
             for a, b in zip(batched, serial))
    return {"scenarios": len(specs), "batched_per_s": len(specs) / tb,
            "one_at_a_time_per_s": len(specs) / ts, "ratio": ts / tb,
            "max_final_y1_difference_m": dy}
