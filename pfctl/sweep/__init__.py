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

Keys are dotted spec keys (:mod:`pfctl.sweep.keys`), with ``[i]`` for a component of a
tuple field and ``_deg`` on an angle field to give degrees. Each scenario is designed
(cached: scenarios that share the vessel, path, guidance and design sections share one
``DIR/designs/<hash>.h5``), simulated (batched over scenarios,
:func:`pfctl.simulate.simulate_many`) and verified (:func:`pfctl.verify.verify_run`), and
becomes one row of ``DIR/table.csv`` and ``DIR/table.h5``. Finished chunks of scenarios
are kept as ``DIR/scenarios/<chunk>.json`` as they finish (one atomic write per chunk),
each result keyed by the hash of the scenario's whole spec (and of the pfctl source, so
that changed code is never served stale results): a rerun does only what is missing, and
a chunk lost to a kill is re-run whole, so the table is bit-identical to an uninterrupted
run's.
A scenario that fails (infeasible design, divergence, an invalid sampled spec) is a row
with its reason.

Engines: a local process pool (default: all cores, at most the cores), inline for one
worker, or an existing Dask distributed cluster (``scheduler="tcp://host:port"``) running
the same tasks, all behind :mod:`concurrent.futures` (:mod:`pfctl.sweep.executors`). The
batching is fixed by the study (``batch_size``), not by the engine, so all give the same
table. A study of more than :data:`pfctl.sweep.expand.MAX_SCENARIOS` scenarios is refused
at once with an estimate of its time and table size; below that, expansion is lazy and the
table is streamed from the store, so memory stays bounded.

Modules, each one concern (dependencies ``study <- keys <- expand <- tasks``;
``runner -> {expand, tasks, executors, store, table}``; only ``store``, ``table`` and
``runner`` touch files):

- :mod:`~pfctl.sweep.study`: the study file's models;
- :mod:`~pfctl.sweep.keys`: dotted spec keys (parse, assign, coerce);
- :mod:`~pfctl.sweep.expand`: scenarios (lazy), hashes, the size budget;
- :mod:`~pfctl.sweep.tasks`: design and chunk tasks (what the workers run; a chunk is
  sent as the study's :class:`~pfctl.sweep.expand.Recipe` and the scenarios' varied
  values, and the worker builds the specs, so that a Dask scheduler holds ~0.1 kB per
  scenario in flight, not its pickled spec);
- :mod:`~pfctl.sweep.executors`: inline, local pool, Dask;
- :mod:`~pfctl.sweep.store`: the resumable store of results and designs;
- :mod:`~pfctl.sweep.runner`: ``load_study``, ``plan_chunks``, ``run_study``;
- :mod:`~pfctl.sweep.table`: table.csv and table.h5;
- figures: :mod:`pfctl.plots.study`.
"""

from .executors import default_workers, make_executor
from .expand import Recipe, Scenario, Study, check_budget, expand, iter_scenarios, recipe
from .keys import FieldKey, assign, coerce, parse_key
from .runner import load_study, plan_chunks, run_study
from .store import code_fingerprint
from .study import (
                    METRICS,
                    RESULT_COLUMNS,
                    GridRange,
                    LogUniform,
                    MonteCarlo,
                    Normal,
                    PlotSpec,
                    StudySpec,
                    Uniform,
)
from .table import read_table
from .tasks import chunk_task, design_task, failure_metrics, scenario_metrics, values_task

__all__ = ["METRICS", "RESULT_COLUMNS", "FieldKey", "GridRange", "LogUniform", "MonteCarlo",
           "Normal", "PlotSpec", "Recipe", "Scenario", "Study", "StudySpec", "Uniform", "assign",
           "check_budget", "chunk_task", "code_fingerprint", "coerce", "default_workers",
           "design_task", "expand", "failure_metrics", "iter_scenarios", "load_study",
           "make_executor", "parse_key", "plan_chunks", "read_table", "recipe", "run_study",
           "scenario_metrics", "values_task"]
