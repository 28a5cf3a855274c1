"""A study's scenarios, lazily: grid points (first axis slowest) times Monte Carlo samples.

Pure: the study is read by :func:`pfctl.sweep.runner.load_study`; here it is only expanded.
:func:`iter_scenarios` is a generator, so that a big study is never held in memory;
:func:`count` and :func:`check_budget` size a study before anything is allocated.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import pickle
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ..build import check_starts
from ..errors import InputError, SpecError
from ..io.yamlspec import UNION_TAGS, check_model, validation_text
from ..spec import Spec
from .keys import FieldKey, assign, current, parse_key
from .study import STUDY_TAGS, GridRange, MonteCarlo, StudySpec

DESIGN_SECTIONS = ("vessel", "path", "guidance", "design")
"""The sections of a spec a design depends on (the design cache key, with
:data:`DESIGN_FIELDS`)."""
DESIGN_FIELDS = {"simulation": ("controller", "law", "sample_time", "delay", "allocation"),
                 "verify": ("envelope", "envelope_grid")}
"""The fields of other sections that ``pfctl design`` reads too: the lag and sampled-data
certificates are of the law and period simulated (``design.synthesis.lag_attrs``,
``sampled_attrs``), the envelope's level search of the law, allocator and grid verify uses
(``envelope.check.design_attrs``). Two scenarios that differ there need two designs."""

MAX_SCENARIOS = 200_000
"""Most scenarios a study may have (the table and the store stream, so memory is bounded;
this bounds the time and the disk, see :func:`check_budget`)."""

SECONDS_PER_SCENARIO = 0.03
"""Typical CPU time of one scenario (design cached; integration and verify) [s]."""

BYTES_PER_CELL = 24
"""Typical size of one table cell in table.csv plus table.h5 [B]."""


@dataclass(frozen=True)
class Study:
    """A validated study file with its base spec."""

    spec: StudySpec
    source: Path
    text: str
    base: Spec
    base_path: Path
    code: str = ""
    """Fingerprint of the code, part of every scenario and design hash."""

    @property
    def name(self) -> str:
        return self.source.stem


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
class VariantAxis:
    """A variants axis: its column ``key``, the variant ``names`` and, per name, its
    overrides ``(FieldKey, value)``."""

    key: str
    names: tuple[str, ...]
    bundles: tuple[tuple[tuple[FieldKey, object], ...], ...]


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=list)


def design_hash(spec: Spec, code: str) -> str:
    """Hash of the design-relevant part of a spec (vessel, path, guidance, design and
    :data:`DESIGN_FIELDS`) and of the code fingerprint ``code``."""
    d = spec.model_dump(mode="json")
    key = {k: d[k] for k in DESIGN_SECTIONS}
    key.update({f"{sec}.{f}": d[sec][f] for sec, fields in DESIGN_FIELDS.items()
                for f in fields})
    return hashlib.sha256(canonical_json({"design": key, "code": code})
                          .encode()).hexdigest()[:16]


def scenario_hash(spec_or_data, code: str) -> str:
    """Hash of a scenario's whole spec and of the code fingerprint ``code``."""
    d = spec_or_data.model_dump(mode="json") if isinstance(spec_or_data, Spec) else spec_or_data
    return hashlib.sha256(canonical_json({"spec": d, "code": code}).encode()
                          ).hexdigest()[:16]


def study_error_text(exc: ValidationError) -> tuple[str, str]:
    """A study's pydantic error as ``(key, message)`` (the wording of the spec reader)."""
    err = exc.errors()[0]
    if err["type"] == "tuple_type" and len(err["loc"]) >= 2 and err["loc"][0] == "grid":
        loc = ".".join(str(p) for p in err["loc"] if p not in STUDY_TAGS)
        return loc, (f"got {err.get('input')!r}; expected a list of values or a range "
                     "{start, stop, num or step}")
    return validation_text(exc, StudySpec, STUDY_TAGS | UNION_TAGS, {})


def _axis_values(v) -> list:
    return v.values() if isinstance(v, GridRange) else list(v)


def _axis_len(v) -> int:
    if isinstance(v, GridRange):
        if v.num is not None:
            return v.num
        return int(math.floor((v.stop - v.start) / v.step * (1 + 1e-12) + 1e-9)) + 1
    return len(v)


def count(st: StudySpec) -> int:
    """Number of scenarios of a study, without expanding it."""
    n = 1
    for v in st.variants.values():
        n *= len(v)
    for v in st.grid.values():
        n *= _axis_len(v)
    if st.monte_carlo is not None:
        n *= st.monte_carlo.samples
    return n


def _duration(seconds: float) -> str:
    for unit, s in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= s:
            return f"{seconds / s:.1f} {unit}"
    return f"{seconds:.0f} s"


def _size(nbytes: float) -> str:
    for unit, b in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if nbytes >= b:
            return f"{nbytes / b:.1f} {unit}"
    return f"{nbytes:.0f} B"


def check_budget(study: Study, limit: int = MAX_SCENARIOS) -> int:
    """The number of scenarios, or InputError (exit 2) with the time and table estimate
    when it is over ``limit``; nothing is allocated."""
    st = study.spec
    n = count(st)
    if n > limit:
        ncols = 2 + len(st.axes) + (1 + len(st.monte_carlo.parameters) if st.monte_carlo
                                    else 0) + 1 + 15
        raise InputError(
            f"{study.source}: {n:.3g} scenarios x ~{SECONDS_PER_SCENARIO * 1e3:.0f} ms "
            f"≈ {_duration(n * SECONDS_PER_SCENARIO)} of CPU and ~"
            f"{_size(n * ncols * BYTES_PER_CELL)} of table (as much again in the store); "
            f"the limit is {limit} scenarios "
            "per study (split it into several studies)")
    return n


def _mc_samples(mc: MonteCarlo) -> dict[str, np.ndarray]:
    out = {}
    for key, dist in mc.parameters.items():
        ss = np.random.SeedSequence(mc.seed, spawn_key=(zlib.crc32(key.encode()),))
        out[key] = dist.sample(np.random.default_rng(ss), mc.samples)
    return out


def _bare(exc: SpecError) -> str:
    """The message of a SpecError without its source and key prefix."""
    msg = getattr(exc, "message", None)
    if msg is None:
        msg = str(exc)
        for pre in (f"{exc.source}: " if exc.source else "", f"{exc.path}: " if exc.path else ""):
            msg = msg.removeprefix(pre)
    return msg


def describe(values: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in values.items()) or "base spec"


def _validate(data: dict, where: str, src: str, values: dict) -> Spec:
    try:
        spec = Spec.model_validate(data)
        check_model(spec)
        return spec
    except ValidationError as exc:
        loc, msg = validation_text(exc)
        raise SpecError(where, f"{describe(values)} gives an invalid spec: {loc}: {msg}",
                        src) from None
    except SpecError as exc:
        raise SpecError(where, f"{describe(values)} gives an invalid spec: {exc.path}: "
                        f"{exc.message}", src) from None


def _keys(study: Study, base: dict):
    st, src = study.spec, str(study.source)
    try:
        sets = [(parse_key(k, base, "set"), v) for k, v in st.set.items()]
        axes: list = []
        vfields: list[FieldKey] = []
        for name, variants in st.variants.items():
            bundles, mine = [], {}
            for vname, over in variants.items():
                keys = [(parse_key(k, base, f"variants.{name}.{vname}"), v)
                        for k, v in over.items()]
                bundles.append(tuple(keys))
                mine.update({(q.names, q.indices): q for q, _ in keys})
            vfields += list(mine.values())  # one axis may set a field in several variants
            axes.append((VariantAxis(name, tuple(variants), tuple(bundles)),
                         list(variants)))
        for k, v in st.grid.items():
            vals = _axis_values(v)
            if len({canonical_json(x) for x in vals}) != len(vals):
                raise SpecError(f"grid.{k}", "duplicate values")
            axes.append((parse_key(k, base, "grid"), vals))
        mc: list[FieldKey] = []
        if st.monte_carlo is not None:
            for k in st.monte_carlo.parameters:
                p = parse_key(k, base, "monte_carlo.parameters")
                cur = current(base, p)
                if isinstance(cur, bool) or not isinstance(cur, (int, float)):
                    raise SpecError(f"monte_carlo.parameters.{k}",
                                    f"not a numeric field (its value is {cur!r})")
                mc.append(p)
    except SpecError as exc:
        raise SpecError(exc.path, _bare(exc), src) from None
    seen: dict = {}
    for p in [q for q, _ in sets] + vfields + [q for q, _ in axes
                                               if isinstance(q, FieldKey)] + mc:
        f = (p.names, p.indices)
        if f in seen:
            raise SpecError(p.key, f"the same field as {seen[f]}", src)
        seen[f] = p.key
    return sets, axes, mc


def _sample(index: int, data: dict, vals: dict, code: str, start: bool = True) -> Scenario:
    try:
        spec = Spec.model_validate(data)
        check_model(spec, start=start)
    except ValidationError as exc:
        loc, msg = validation_text(exc)
        return Scenario(index, vals, None, scenario_hash(json.loads(canonical_json(data)),
                                                         code), "", invalid=f"{loc}: {msg}")
    except SpecError as exc:
        return Scenario(index, vals, None, scenario_hash(json.loads(canonical_json(data)),
                                                         code), "",
                        invalid=f"{exc.path}: {exc.message}")
    return Scenario(index, vals, spec, scenario_hash(spec, code), design_hash(spec, code))


@dataclass(frozen=True)
class Recipe:
    """How a scenario's spec is made from its varied values (:attr:`Scenario.values`):
    the base spec's data with the study's fixed ``set`` overrides, then the grid axes'
    and the Monte Carlo parameters' values assigned, as :func:`iter_scenarios` does. A
    chunk task carries one recipe and the scenarios' values (~0.1 kB each) instead of
    their validated specs, and the worker builds the specs (:meth:`spec`)."""

    fixed: dict
    axes: tuple
    """The grid axes in order: :class:`~pfctl.sweep.keys.FieldKey` or
    :class:`VariantAxis`."""
    mc: tuple[FieldKey, ...]
    code: str

    def spec(self, values: dict) -> Spec:
        """The spec of the scenario with these ``values`` (validated; the expansion has
        checked the scenario already)."""
        data = _tree_copy(self.fixed)
        for p in self.axes:
            v = values[p.key]
            if isinstance(p, VariantAxis):
                for q, x in p.bundles[p.names.index(v)]:
                    assign(data, q, x)
            else:
                assign(data, p, v)
        for p in self.mc:
            assign(data, p, float(values[p.key]))
        return Spec.model_validate(data)


def recipe(study: Study) -> Recipe:
    """The :class:`Recipe` of a study's scenarios (SpecError for invalid keys or fixed
    values, as :func:`iter_scenarios`)."""
    fixed, axes, mc = _fixed(study)
    return Recipe(fixed, tuple(p for p, _ in axes), tuple(mc), study.code)


def _fixed(study: Study):
    """The base spec with the study's ``set`` values (validated), and the grid axes and
    Monte Carlo keys: ``(fixed mapping, axes, mc)``."""
    src = str(study.source)
    base = study.base.model_dump()
    sets, axes, mc = _keys(study, base)
    fixed = copy.deepcopy(base)
    for p, v in sets:
        assign(fixed, p, v)
    if sets:
        _validate(fixed, "set", src, {p.key: v for p, v in sets})
    return fixed, axes, mc


def iter_scenarios(study: Study) -> Iterator[Scenario]:
    """The scenarios of a study, in order, one at a time: grid points (first axis
    slowest), and at each grid point the Monte Carlo samples. Invalid keys and fixed
    values raise SpecError before the first scenario; an invalid grid point raises when
    reached; an invalid Monte Carlo sample is a scenario marked invalid; two scenarios
    with the same spec raise SpecError."""
    fixed, axes, mc = _fixed(study)
    return _generate(study, fixed, axes, mc, study.spec, str(study.source), study.code)


def _generate(study, fixed, axes, mc, st, src, code) -> Iterator[Scenario]:
    samples = _mc_samples(st.monte_carlo) if st.monte_carlo is not None else {}
    n_mc = st.monte_carlo.samples if st.monte_carlo is not None else 0
    seen: dict[str, int] = {}
    index = 0
    for point in itertools.product(*[vals for _, vals in axes]):
        data_g = copy.deepcopy(fixed)
        values = {}
        for (p, _), v in zip(axes, point):
            if isinstance(p, VariantAxis):
                for q, x in p.bundles[p.names.index(v)]:
                    assign(data_g, q, x)
            else:
                assign(data_g, p, v)
            values[p.key] = v
        if not mc:
            spec = _validate(data_g, "grid", src, values)
            todo: Iterator[Scenario] = iter([Scenario(index, values, spec,
                                                      scenario_hash(spec, code),
                                                      design_hash(spec, code))])
        else:
            todo = _samples_at(index, data_g, values, mc, samples, n_mc, code)
        for sc in todo:
            if sc.hash in seen:
                raise SpecError("grid", f"scenarios {seen[sc.hash]} and {sc.index} are the "
                                f"same spec ({describe(sc.values)})", src)
            seen[sc.hash] = sc.index
            index += 1
            yield sc


def _tree_copy(data):
    """A deep copy of a spec mapping (plain dicts, lists, numbers, strings): a pickle
    round trip, ~5x faster than ``copy.deepcopy`` (which was half of a 1e5-scenario
    study's expansion time)."""
    return pickle.loads(pickle.dumps(data, protocol=pickle.HIGHEST_PROTOCOL))


START_BLOCK = 256
"""Monte Carlo samples whose starts are checked together (:func:`pfctl.build.check_starts`:
one vectorized closest-point search instead of one per sample); bounds the memory."""


def _samples_at(index0, data_g, values, mc, samples, n_mc, code) -> Iterator[Scenario]:
    for b0 in range(0, n_mc, START_BLOCK):
        block, datas = [], []
        for i in range(b0, min(b0 + START_BLOCK, n_mc)):
            data = _tree_copy(data_g)
            vals = dict(values, sample=i)
            for p in mc:
                v = float(samples[p.key][i])
                assign(data, p, v)
                vals[p.key] = v
            block.append(_sample(index0 + i, data, vals, code, start=False))
            datas.append(data)
        ok = [j for j, sc in enumerate(block) if sc.spec is not None]
        for j, err in zip(ok, check_starts([block[j].spec for j in ok])):
            if err is not None:  # as _sample makes it for a SpecError
                sc = block[j]
                block[j] = Scenario(sc.index, sc.values, None, scenario_hash(
                    json.loads(canonical_json(datas[j])), code), "",
                    invalid=f"{err.path}: {err.message}")
        yield from block


def expand(study: Study) -> list[Scenario]:
    """All scenarios of a study as a list (:func:`iter_scenarios` for big studies)."""
    check_budget(study)
    return list(iter_scenarios(study))
