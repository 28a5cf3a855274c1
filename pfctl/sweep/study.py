"""The study file's models: strict, frozen pydantic models like :mod:`pfctl.spec`.

The format is described in :mod:`pfctl.sweep`; this module holds no I/O.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import Discriminator, Field, Tag, model_validator

from ..spectypes import FiniteFloat, PosFloat
from ..spectypes import StrictModel as _Frozen

STEADY_WINDOW = 300.0
"""The steady-state window: the last 300 s of a run [s]."""

CAPTURE_LEVEL = 5.0
"""The capture band: a run is captured when |y1| first comes within 5 m [m]."""

METRICS = ("final_abs_y1", "rms_y1", "steady_abs_y1", "capture_time", "settling_time_5m",
           "settling_time_1m", "peak_force_over_capacity", "time_saturated", "v1dot_margin",
           "y1_bound", "y1_linear_bound", "tail_abs_y1", "y1_tail_bound",
           "linear_bound_ratio", "tail_bound_ratio")
"""Numeric result columns: final and RMS |y1| [m]; steady-state |y1|, the largest |y1| in
the last :data:`STEADY_WINDOW` of the run (all of it if shorter) [m]; capture time, the
first time |y1| <= :data:`CAPTURE_LEVEL` [s] (the transient, apart from the steady state);
settling times to 5 m and 1 m, from then on within [s] (NaN: never); peak |tau|/capacity
[-], time with a thruster at its limit [s], worst normalized V1dot margin at unsaturated
samples, ``-max V1dot / max |V1dot|`` [-] (NaN without V1); for a ``bounded`` run the
ultimate |y1| bounds of verify's "V1 along trajectory" check [m]: ``y1_bound`` the
rigorous nested-region level ``sqrt(2 V_res)`` and ``y1_linear_bound`` the first-order one
(docs/theory.md sec. 6.5a; NaN where the check gives none); ``tail_abs_y1``, the observed
ultimate |y1|: the largest |y1| over the run's tail, its last quarter (the window the
first-order bound measures ``d`` on, ``pfctl.verify.linear_bound.TAIL_FRACTION``) [m];
``y1_tail_bound``, the a posteriori bound on that tail maximum (sec. 6.5a: the exact input
of the linearized loop evaluated on the samples, sound up to their sampling) [m]; and the
ratios ``linear_bound_ratio = y1_linear_bound / tail_abs_y1`` and ``tail_bound_ratio =
y1_tail_bound / tail_abs_y1`` [-] (1 is tight; below 1 the bound is violated)."""

RESULT_COLUMNS = ("status", "reason", *METRICS, "v1_check", "verify_status",
                  "failed_check", "t_end", "nfev")
"""The result columns of every row, after the varied values; ``failed_check`` names the
first check (in verify's order) that failed a ``fail`` row (empty otherwise)."""

STUDY_TAGS = frozenset({"list", "range", "uniform", "normal", "log_uniform"})
"""Union tags of the study models that pydantic puts into error locations."""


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

class StudySpec(_Frozen):
    """A batch study of one base spec."""

    base: str
    """Path of the base spec YAML, relative to the study file."""
    description: str | None = None
    set: dict[str, Any] = {}
    """Overrides applied to every scenario: dotted path -> value."""
    variants: dict[str, dict[str, dict[str, Any]]] = {}
    """Named alternatives that set several fields at once: axis name -> {variant name ->
    {dotted path -> value}}, e.g. ``controller: {ilos_pid: {simulation.controller:
    ilos_pid}, compensating: {simulation.law: feedforward_current}}``. Each axis is crossed
    with the grid (before its axes, slowest); its column holds the variant's name."""
    grid: dict[str, GridAxis] = {}
    """Axes: dotted path -> list of values or a range; the scenarios are their product."""
    monte_carlo: MonteCarlo | None = None
    compare: str | None = None
    """A grid or variants axis (e.g. ``simulation.controller``) whose values are compared in
    ``compare.png``, ``steady_state.png`` and ``summary.json``."""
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
        for k, v in self.variants.items():
            if not v:
                raise ValueError(f"variants axis {k} has no variants")
            if k in self.grid or "." in k or "[" in k:
                raise ValueError(f"variants axis {k}: give a plain name that is not a grid "
                                 "axis (its column holds the variant names)")
        if self.compare is not None and self.compare not in self.axes:
            raise ValueError(f"compare: {self.compare} is not a grid or variants axis")
        return self

    @property
    def axes(self) -> list[str]:
        """The varied columns in scenario order: variants axes, then grid axes."""
        return [*self.variants, *self.grid]
