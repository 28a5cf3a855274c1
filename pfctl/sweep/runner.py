"""``pfctl sweep``: plan the chunks of a study, run them on an executor, store, tabulate.

:func:`plan_chunks` is pure; :func:`run_study` is a submit/collect loop around it with an
``on_progress(done, total)`` callback (the CLI draws the progress bar).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass, replace
from pathlib import Path

from ..errors import SpecError
from ..io.rundirs import RESULTS, check_writable
from .executors import make_executor
from .expand import Scenario, Study, check_budget, iter_scenarios, recipe, study_error_text
from .store import ResultStore, code_fingerprint
from .study import METRICS, StudySpec
from .summary import compare_summary
from .table import table_row, write_summary, write_table
from .tasks import (
    build_envelope_task,
    envelope_rows_task,
    envelope_task,
    failure_metrics,
    synth_task,
    values_task,
    warm_compiled,
)

KEEP_IN_MEMORY = 10_000
"""Studies up to this many scenarios are expanded once and kept; bigger ones are expanded
again (lazily) for the run, so that memory stays bounded."""


def load_study(path) -> Study:
    """Read and validate a study file and its base spec (SpecError / InputError); the
    keys and values it varies are checked by :func:`pfctl.sweep.expand.iter_scenarios`."""
    from pydantic import ValidationError

    from ..io import yamlspec

    path = Path(path)
    text = yamlspec.read_spec_text(path)
    data = yamlspec.parse_yaml(text, str(path))
    if not isinstance(data, dict):
        raise SpecError("", "expected a mapping with base and grid and/or monte_carlo",
                        str(path))
    try:
        st = StudySpec.model_validate(yamlspec.tuplify(data))
    except ValidationError as exc:
        loc, msg = study_error_text(exc)
        raise SpecError(loc, msg, str(path)) from None
    base_path = (path.parent / st.base)
    if not base_path.is_file():
        raise SpecError("base", f"{base_path}: no such spec file", str(path))
    base, _ = yamlspec.load_spec(base_path)
    return Study(st, path, text, base, base_path, code_fingerprint())


@dataclass(frozen=True)
class Chunk:
    """Scenarios run as one task (or finished together, ``invalid``); ``design``: their
    design hash."""

    design: str
    scenarios: tuple[Scenario, ...]
    invalid: bool = False


def plan_chunks(scenarios: Iterable[Scenario], done, batch_size: int,
                group: Callable | None = None) -> Iterator[Chunk]:
    """The chunks of a study, lazily, without the scenarios in ``done``.

    Scenarios are grouped by design and by ``group(spec)`` (default
    :func:`pfctl.simulate.batch_key`: what can be integrated together), in order; each group
    is cut into consecutive pieces of ``batch_size``. The pieces are fixed by the study,
    not by what is done, so a chunk re-run after an interruption has the same scenarios.
    Invalid scenarios are chunked likewise. A full piece is yielded as soon as it is
    complete, the rest at the end; a piece whose scenarios are all done is skipped.
    """
    if group is None:
        from ..simulate import batch_key as group
    groups: dict[tuple, list[Scenario]] = {}

    def emit(key, part):
        todo = tuple(s for s in part if s.hash not in done)
        if todo:
            return Chunk(key[0], todo, key[0] == "")
        return None

    for sc in scenarios:
        key = ("", "invalid") if sc.invalid is not None else (sc.design, group(sc.spec))
        part = groups.setdefault(key, [])
        part.append(sc)
        if len(part) == batch_size:
            ch = emit(key, part)
            groups[key] = []
            if ch is not None:
                yield ch
    for key, part in groups.items():
        ch = emit(key, part) if part else None
        if ch is not None:
            yield ch


class _Run:
    """The state of one run: designs known, chunks waiting for a design, tasks in flight.

    A design is solved in two tasks, the synthesis (:func:`~.tasks.synth_task`), then the
    envelope's level search (:func:`~.tasks.envelope_task`), then the envelope at that
    level (:func:`~.tasks.build_envelope_task`, built once and sent with the design's
    chunks: each worker built it in its first chunk before), on the first worker whose
    deferred chunk returns after the search. Until the design is whole the other workers
    run chunks on the synthesis alone with the envelope check deferred (it is verify's
    last check, and the only one that needs the level), one after another; their rows
    are completed by :func:`~.tasks.envelope_rows_task` once the design is whole, and
    stored only then (a chunk is stored whole or not at all).
    """

    def __init__(self, store: ResultStore, executor, on_progress, total: int, done: int,
                 recipe=None):
        self.store, self.ex, self.recipe = store, executor, recipe
        self.on_progress = on_progress or (lambda done, total: None)
        self.total, self.done = total, done
        self.designs: dict[str, object] = {}
        self.failures: dict[str, tuple] = {}
        self.waiting: dict[str, list[Chunk]] = {}
        self.ready: deque[Chunk] = deque()
        self.inflight: dict = {}
        self.new = 0
        self.solved = self.cached = 0
        self.deferred: dict[str, list] = {}
        """Design hash -> chunks run with the envelope check deferred, waiting for it."""
        self.synths: dict[str, object] = {}
        """Design hash -> its synthesis alone (for chunks run with the envelope deferred)."""
        self.pending: dict[str, tuple] = {}
        """Design hash -> (spec, design with its level) whose envelope is to be built."""
        self.shipped: dict[str, object] = {}
        """Design hash -> its envelope (:func:`~.tasks.build_envelope_task`), sent with
        its chunks."""

    @property
    def held(self) -> int:
        return len(self.ready) + sum(len(v) for v in self.waiting.values())

    def finish(self, chunk: Chunk, results: list[dict]) -> None:
        self.store.put(list(zip(chunk.scenarios, results)))
        self.new += len(results)
        self.done += len(results)
        self.on_progress(self.done, self.total)

    def design_known(self, dh: str, design, failure) -> None:
        self.designs[dh] = design
        self.failures[dh] = failure
        for ch in self.waiting.pop(dh, []):
            self.route(ch)

    def route(self, ch: Chunk) -> None:
        """A chunk whose design is known: to the queue, or finished with the failure."""
        if self.designs[ch.design] is None:
            self.finish(ch, [failure_metrics(*self.failures[ch.design]) for _ in ch.scenarios])
        else:
            self.ready.append(ch)

    def add(self, ch: Chunk) -> None:
        if ch.invalid:
            self.finish(ch, [failure_metrics("invalid", sc.invalid) for sc in ch.scenarios])
            return
        dh = ch.design
        if dh in self.designs:
            self.route(ch)
            return
        first = dh not in self.waiting
        self.waiting.setdefault(dh, []).append(ch)
        if first:
            self._design(dh, ch.scenarios[0].spec)

    def prefetch(self, dh: str, spec) -> None:
        """Start the design ``dh`` of ``spec`` before any chunk of it is planned (the
        study's first scenario's, while the rest of the study is expanded)."""
        if dh not in self.designs and dh not in self.waiting:
            self.waiting[dh] = []
            self._design(dh, spec)

    def _design(self, dh: str, spec) -> None:
        c = self.store.cached_design(dh)
        if c is not None:
            self.cached += 1
            self.design_known(dh, *c)
        else:
            self.inflight[self.ex.submit(synth_task, spec)] = ("synth", dh, spec)

    def _chunk_args(self, ch: Chunk) -> tuple:
        return (self.recipe, [s.values for s in ch.scenarios], [s.hash for s in ch.scenarios])

    def _start_deferred(self, dh: str, synth, count: int | None = None) -> None:
        """Chunks of ``dh`` on the synthesis alone, ``count`` of them (default: one per
        worker but the one that searches the envelope level)."""
        self.synths[dh] = synth
        todo = self.waiting.get(dh, [])
        for _ in range(max(1, self.ex.capacity // 2 - 1) if count is None else count):
            if not todo:
                return
            ch = todo.pop(0)
            fut = self.ex.submit(values_task, *self._chunk_args(ch), synth, True)
            self.inflight[fut] = ("deferred", dh, ch)

    def _complete(self, dh: str, ch: Chunk, rows: list, inputs: list) -> None:
        """A deferred chunk whose design is known: its envelope checks, or the failure."""
        if self.designs[dh] is None:
            self.finish(ch, [failure_metrics(*self.failures[dh]) for _ in ch.scenarios])
            return
        fut = self.ex.submit(envelope_rows_task, *self._chunk_args(ch), self.designs[dh],
                             rows, inputs, self.shipped.get(dh))
        self.inflight[fut] = ("chunk", dh, ch)

    def _deferred_running(self, dh: str) -> bool:
        return any(k == "deferred" and h == dh for k, h, _ in self.inflight.values())

    def _build_envelope(self, dh: str) -> None:
        """The envelope of ``dh`` at its searched level, built once for every worker
        (:func:`~.tasks.build_envelope_task`); its chunks run deferred meanwhile."""
        spec, full = self.pending.pop(dh)
        fut = self.ex.submit(build_envelope_task, full, spec)
        self.inflight[fut] = ("envelope", dh, (spec, full))

    def _whole(self, dh: str, spec, full, failure) -> None:
        """The design ``dh`` is whole (or failed): stored, its chunks run, its deferred
        chunks completed."""
        self.solved += 1
        self.design_known(dh, self.store.put_design(dh, spec, full, failure), failure)
        for ch, rows, inputs in self.deferred.pop(dh, []):
            self._complete(dh, ch, rows, inputs)

    def submit_ready(self) -> None:
        while self.ready and len(self.inflight) < self.ex.capacity:
            ch = self.ready.popleft()
            fut = self.ex.submit(values_task, *self._chunk_args(ch), self.designs[ch.design],
                                 False, self.shipped.get(ch.design))
            self.inflight[fut] = ("chunk", ch.design, ch)

    def collect(self) -> None:
        fin, _ = wait(set(self.inflight), return_when=FIRST_COMPLETED)
        for fut in fin:
            kind, dh, what = self.inflight.pop(fut)
            res = fut.result()
            if kind == "synth":
                d, failure = res
                if d is None:
                    self.solved += 1
                    self.design_known(dh, self.store.put_design(dh, what, d, failure),
                                      failure)
                    continue
                fut = self.ex.submit(envelope_task, d, what)
                self.inflight[fut] = ("attrs", dh, (what, d))
                self._start_deferred(dh, self.store.roundtrip_design(dh, what, d))
            elif kind == "attrs":
                (spec, d), (extra, failure) = what, res
                full = None if failure else (replace(d, attrs={**d.attrs, **extra})
                                             if extra else d)
                if full is None or not extra:
                    self._whole(dh, spec, full, failure)
                    continue
                self.pending[dh] = (spec, full)
                if self.ex.capacity > 1 and self._deferred_running(dh) \
                        and self.waiting.get(dh):
                    # this worker takes a chunk; the one whose deferred chunk returns
                    # next builds the envelope (the level search's worker has waited
                    # for the synthesis: the work is shared more evenly)
                    self._start_deferred(dh, self.synths[dh], 1)
                else:
                    self._build_envelope(dh)
            elif kind == "envelope":
                (spec, full), shipped = what, res
                if shipped is not None:
                    self.shipped[dh] = shipped
                self._whole(dh, spec, full, None)
            elif kind == "deferred":
                if dh in self.designs:
                    self._complete(dh, what, *res)
                    continue
                self.deferred.setdefault(dh, []).append((what, *res))
                if dh in self.pending:  # this worker builds the envelope
                    self._build_envelope(dh)
                elif self.ex.capacity > 1:  # the level is still searched: this worker
                    self._start_deferred(dh, self.synths[dh], 1)  # takes the next chunk
            else:
                self.finish(what, res)

    def run(self, chunks: Iterator[Chunk]) -> None:
        exhausted = False
        while True:
            while not exhausted and self.held < self.ex.capacity \
                    and len(self.inflight) < self.ex.capacity:
                ch = next(chunks, None)
                if ch is None:
                    exhausted = True
                else:
                    self.add(ch)
                self.submit_ready()
            self.submit_ready()
            if not self.inflight:
                if exhausted and not self.held:
                    return
                if not self.ready:  # pragma: no cover - a design is always in flight
                    raise RuntimeError("sweep: chunks wait for a design that is not running")
                continue
            self.collect()


def _plot_rows(study: Study, rows: Iterable[dict]) -> list[dict]:
    keep = ("status", *METRICS, *study.spec.axes)
    return [{k: r.get(k) for k in keep} for r in rows]


def run_study(study_path, out=None, workers: int | None = None,
              scheduler: str | None = None, on_progress=None,
              connect_timeout: float = 10.0) -> dict:
    """``pfctl sweep``: run (or resume) a study; write the table and plots.

    ``on_progress(done, total)`` is called with the scenarios done so far (stored ones
    first). Returns a summary: counts, wall time, the files written.
    """
    from ..plots.study import prewarm, write_plots

    t0 = time.perf_counter()
    study = load_study(study_path)
    n = check_budget(study)
    out = Path(out) if out else RESULTS / study.name
    check_writable(out)
    executor = make_executor(workers, scheduler, connect_timeout)
    start = getattr(executor, "start", None)
    if start is not None:  # the workers start while the study is expanded
        start()
    try:
        store = ResultStore(out, study.code)
        run = _Run(store, executor, on_progress, 0, 0, recipe(study))
        # One pass validates every scenario (and finds duplicates) before anything is
        # written; the first scenario's design starts meanwhile (nothing is written
        # before the expansion has passed: a design is stored when collected).
        kept: list[Scenario] = []
        order: list[str] = []
        for sc in iter_scenarios(study):
            order.append(sc.hash)
            if n <= KEEP_IN_MEMORY:
                kept.append(sc)
            if len(order) == 1 and sc.spec is not None:
                run.prefetch(sc.design, sc.spec)
                if getattr(executor, "capacity", 1) > 1:  # an idle worker loads it
                    executor.submit(warm_compiled)
    except BaseException:
        executor.shutdown(wait=True, cancel_futures=True)
        raise

    def scenarios():
        return iter(kept) if n <= KEEP_IN_MEMORY else iter_scenarios(study)

    # matplotlib's import and mathtext grammar while the workers run (a core is idle
    # during the design): the figures at the end only draw
    warm = threading.Thread(target=prewarm, name="pfctl-plots-prewarm", daemon=True)
    warm.start()
    n_cached = sum(h in store for h in order)
    run.total = len(order)
    run.done = n_cached
    run.on_progress(n_cached, len(order))
    try:
        run.run(plan_chunks(scenarios(), store, study.spec.batch_size))
    except BaseException:
        for fut in run.inflight:
            fut.cancel()
        executor.shutdown(wait=True, cancel_futures=True)
        raise
    # the workers exit (~0.5 s: their interpreters' teardown) while the table and the
    # figures are written
    closer = threading.Thread(target=executor.shutdown, name="pfctl-sweep-shutdown")
    closer.start()

    def rows():
        return (table_row(store.get(h)) for h in order)

    try:
        warm.join()
        files = write_table(out, study, rows)
        plot_rows = _plot_rows(study, rows())
        files += write_plots(out, study, plot_rows)
    finally:
        closer.join()
    compared = None
    if study.spec.compare is not None:
        compared = compare_summary(plot_rows, study.spec.compare)
        files.append(write_summary(out, compared))
    status: dict[str, int] = {}
    for r in plot_rows:
        status[r["status"]] = status.get(r["status"], 0) + 1
    wall = time.perf_counter() - t0
    return {"study": str(study.source), "out": str(out), "scenarios": len(order),
            "run": run.new, "already_done": n_cached, "status_counts": status,
            "designs_solved": run.solved, "designs_cached": run.cached,
            "wall_time": wall, "scenarios_per_second": run.new / wall if wall > 0 else 0.0,
            "files": [str(f) for f in files], "compare": compared}
