"""The work a worker does: design one spec; simulate and verify one chunk of scenarios.

Picklable top-level functions of specs and designs, returning plain result mappings. No
I/O: this is what the workers import (:func:`warm_up`).
"""

from __future__ import annotations

import numpy as np

from ..errors import InfeasibleError
from ..spec import Spec
from .expand import Recipe, canonical_json, scenario_hash
from .study import CAPTURE_LEVEL, RESULT_COLUMNS, STEADY_WINDOW


def simulate_many(specs: list[Spec], design) -> list:
    """The batched engine (the one place the sweep calls it).

    The compiled engine (:mod:`pfctl.ode_jit`, numba installed) takes every group it covers,
    whatever its size; a row's result does not depend on its batch there. On the reference
    engines a scenario's result depends on the batch it is integrated in, at round-off
    (measured on sweep_mc: 2e-12..9e-12 relative in eta/nu after 200 s): the engine's 2-D products
    ``(n, 3) @ (3, m)`` go to BLAS gemm for two or more active rows and to gemv for one,
    and the two kernels accumulate differently (1 ulp), which the integration amplifies.
    Hence the runner fixes the chunks by the study (:func:`pfctl.sweep.plan_chunks`) and
    the store keeps a chunk whole or not at all, so that a resume reproduces them.

    The engine is picked by the group size (:data:`pfctl.simulate.BATCH_MIN`): a group of
    a chunk smaller than that runs one scenario at a time on the scalar kernel. The chunk
    fixes the groups, so the choice (and the round-off it brings) is the same on every
    run and resume of a study.
    """
    from ..simulate import BATCH_MIN, simulate_many

    return simulate_many(specs, design, batch_min=BATCH_MIN, compiled=True)


def warm_up() -> None:
    """Import the modules a task needs, once per worker process (pool initializer).

    Not numba's compiled code (~0.4 s: :func:`warm_compiled`): the worker that takes the
    study's first design would load it before the synthesis, on the study's critical
    path. The runner sends :func:`warm_compiled` as a task after that design, so that the
    other worker loads it meanwhile; a worker that has not run it loads the same code on
    first use (the same numbers: the same compiled functions)."""
    from .. import simulate, verify  # noqa: F401
    from ..design import synthesis  # noqa: F401


def warm_compiled() -> None:
    """Load the compiled sweep engine and the compiled residual search into this worker
    (a task: see :func:`warm_up`)."""
    from .. import ode_jit
    from ..verify import residual_jit
    from ..verify.lyapunov import residual_level

    ode_jit.warm()  # numba's on-disk cache: ~0.5 s once per worker
    residual_jit.warm()
    # the search as verify calls it: on the cached read-only rays, another signature of
    # the compiled search than residual_jit.warm's (a second cache load, or on a fresh
    # cache a ~1.7 s compile, in the first chunk otherwise)
    residual_level(1.0, 1.0, 0.1, 0.1, 0.1, 0.5, 0.5)


def design_task(spec: Spec):
    """Synthesize one design: ``(Design, None)`` or ``(None, (status, reason))``.

    The design carries the envelope's level limits (:func:`pfctl.envelope.design_attrs`,
    with ``verify.envelope`` on; ``pfctl design`` leaves the search to verify): the search
    runs once here instead of once in every worker process that verifies a run of it
    (``envelope_of`` memoizes per process only); verify evaluates the bound at the stored
    level, the same level."""
    from dataclasses import replace

    d, failure = synth_task(spec)
    if d is None:
        return d, failure
    extra, failure = envelope_task(d, spec)
    if failure is not None:
        return None, failure
    return (replace(d, attrs={**d.attrs, **extra}) if extra else d), None


def synth_task(spec: Spec):
    """The first half of :func:`design_task`: the synthesis alone, ``(Design, None)`` or
    ``(None, (status, reason))``. The runner starts a chunk on it (the envelope check
    deferred) while :func:`envelope_task` searches the level on another worker."""
    from ..design.synthesis import synthesize

    try:
        return synthesize(spec), None
    except InfeasibleError as exc:
        return None, ("infeasible", str(exc))
    except Exception as exc:  # a failed design is a row, not a crash of the study
        return None, ("error", f"design: {type(exc).__name__}: {exc}")


def envelope_task(design, spec: Spec):
    """The second half of :func:`design_task`: the envelope's level limits of a
    synthesized design (:func:`pfctl.envelope.design_attrs`), ``(attrs, None)`` or
    ``(None, (status, reason))``."""
    from .. import envelope

    try:
        return envelope.design_attrs(design, spec), None
    except Exception as exc:  # noqa: BLE001 - a failed design is a row
        return None, ("error", f"design: {type(exc).__name__}: {exc}")


def level_task(design, spec: Spec):
    """:func:`envelope_task` and the envelope verify then builds from the limits, once for
    every worker: ``(attrs, failure, shipped)``, ``shipped`` ``(key, Envelope)`` for
    :func:`adopt_envelope` (None: no envelope check, or its envelope failed here: each
    worker then builds it, as without this).

    A worker builds that envelope (the bound at the stored level on the full grid, ~1.1 s
    on sweep_mc) once per process; shipped with the chunks it is built once per study."""
    from dataclasses import replace

    extra, failure = envelope_task(design, spec)
    if failure is not None or not extra:
        return extra, failure, None
    return extra, None, build_envelope_task(replace(design, attrs={**design.attrs, **extra}),
                                            spec)


def build_envelope_task(design, spec: Spec):
    """The second half of :func:`level_task`: ``(key, Envelope)`` of a design that carries
    its level limits, or None (its envelope failed here: each worker's verify then builds
    it and reports why)."""
    from ..envelope.check import envelope_key, envelope_of

    coarse = _coarse(spec)
    try:
        return envelope_key(design, coarse), envelope_of(design, coarse)
    except Exception:  # noqa: BLE001 - the workers' verify reports it, as without this
        return None


def adopt_envelope(design, spec: Spec, shipped) -> bool:
    """Make ``shipped`` (:func:`level_task`) this process's envelope of ``design`` and
    ``spec`` when it was computed for them (the same key :func:`pfctl.envelope.envelope_of`
    remembers it by: the same inputs, the same envelope); else verify computes it."""
    from ..envelope.check import remember

    return shipped is not None and remember(design, _coarse(spec), *shipped)


def _coarse(spec: Spec) -> Spec:
    """The spec with the cheapest verify grid: the trajectory checks only need the grid
    for ``min lambda(Q)`` and ``max |P F|`` over the parameter box, and ``F`` is affine
    in ``p`` (and in every ``q`` when none enters ``M``), so they are attained at the ends
    of ``p``, which every grid holds (in floating point a finer grid's interior may read
    ``min lambda(Q)`` an ulp lower where it is flat in ``p``). With ``q`` in ``M`` the
    interior ``q`` values (``verify.q_points``) are kept."""
    v = spec.verify.model_copy(update={"grid_points": 2, "samples": 10})
    return spec.model_copy(update={"verify": v})


def steady_abs_y1(t, y1, window: float = STEADY_WINDOW) -> float | None:
    """The largest ``|y1|`` [m] at the samples ``t >= t_end - window`` [s] (None: no
    samples)."""
    t = np.asarray(t, float)
    if t.size == 0:
        return None
    return float(np.max(np.abs(np.asarray(y1, float)[t >= t[-1] - window])))


def capture_time(t, y1, level: float = CAPTURE_LEVEL) -> float | None:
    """The first time [s] with ``|y1| <= level`` [m] (None: never)."""
    inside = np.flatnonzero(np.abs(np.asarray(y1, float)) <= level)
    return float(np.asarray(t, float)[inside[0]]) if inside.size else None


def tail_ratios(t, y1, bounds: dict) -> dict:
    """``tail_abs_y1``, the largest ``|y1|`` [m] over the run's last quarter (the window of
    the first-order bound, docs/theory.md sec. 6.5a), and each bound over it [-]."""
    from ..verify.linear_bound import TAIL_FRACTION

    t = np.asarray(t, float)
    if t.size == 0:
        return dict(tail_abs_y1=None, linear_bound_ratio=None, tail_bound_ratio=None)
    obs = float(np.max(np.abs(np.asarray(y1, float))[t >= t[-1] - TAIL_FRACTION
                                                      * (t[-1] - t[0])]))

    def ratio(b):
        return None if b is None or obs <= 0 else float(b / obs)

    return dict(tail_abs_y1=obs, linear_bound_ratio=ratio(bounds.get("y1_linear_bound")),
                tail_bound_ratio=ratio(bounds.get("y1_tail_bound")))


ENVELOPE_SIGNALS = ("t", "V1", "thrust", "saturated")
"""What the deferred envelope check reads of a run (:func:`finish_envelope`)."""


def scenario_metrics(spec: Spec, design, traj, design_checks, envelope: bool = True
                     ) -> dict:
    """The result columns of one simulated scenario, from :func:`verify_run`.

    ``design_checks``: the run-independent checks of :func:`verify_run` for this design
    and spec at full resolution (computed once per design); the trajectory checks come
    from ``verify_run`` on the in-memory results. ``envelope=False``: without the envelope
    check (the last one), which :func:`finish_envelope` adds later.
    """
    from ..verify import FAIL, overall, verify_run

    attrs = traj.attrs  # a property that builds a new mapping at every access
    checks = verify_run(_coarse(spec), design, traj.data, attrs, run_only=True,
                        trusted=True, envelope=envelope)
    names = {c.name for c in design_checks}
    checks = list(design_checks) + [c for c in checks if c.name not in names]
    by = {c.name: c for c in checks}
    perf = by["performance"].detail
    v1 = by.get("V1 along trajectory")
    data = traj.data
    y1 = np.asarray(data["errors"], float)[:, 1]
    ok = ~np.asarray(data["saturated"], bool)
    V1dot = np.asarray(data["V1dot"], float)[ok]
    vd = v1.detail if v1 is not None and isinstance(v1.detail, dict) else {}
    bounds: dict[str, float | None] = {
        k: (float(vd[src]) if vd.get(src) is not None else None)
              for k, src in (("y1_bound", "y1_ultimate_bound"),
                             ("y1_linear_bound", "y1_linear_bound"),
                             ("y1_tail_bound", "y1_tail_bound"))}
    bounds.update(tail_ratios(data["t"], y1, bounds))
    margin = None
    if V1dot.size and np.all(np.isfinite(V1dot)):
        scale = float(np.max(np.abs(V1dot)))
        margin = float(-np.max(V1dot) / scale) if scale > 0 else 0.0
    return dict(status=attrs["status"], reason=attrs["message"],
                final_abs_y1=perf["final_abs_y1"], rms_y1=perf["rms_y1"],
                steady_abs_y1=steady_abs_y1(data["t"], y1),
                capture_time=capture_time(data["t"], y1),
                settling_time_5m=perf["settling_time_5m"],
                settling_time_1m=perf["settling_time_1m"],
                peak_force_over_capacity=perf["peak_force_over_capacity"],
                time_saturated=perf["time_saturated"], v1dot_margin=margin, **bounds,
                v1_check=v1.status if v1 is not None else None,
                verify_status=overall(checks),
                failed_check=next((c.name for c in checks if c.status == FAIL), None),
                t_end=float(data["t"][-1]) if len(data["t"])
                else 0.0, nfev=int(attrs.get("integrator_nfev", 0)))


def failure_metrics(status: str, reason: str) -> dict:
    out = {k: None for k in RESULT_COLUMNS}
    out.update(status=status, reason=reason, verify_status="not run")
    return out


def chunk_task(specs: list[Spec], design, defer_envelope: bool = False):
    """Simulate (batched) and verify scenarios that share ``design``; one result per spec.

    A failure of the batch falls back to one scenario at a time, so that one bad scenario
    is one failed row.

    ``defer_envelope``: ``design`` is the synthesis alone (its envelope level is being
    searched elsewhere); the rows lack the envelope check and ``(rows, inputs)`` is
    returned, ``inputs`` per row what :func:`finish_envelope` needs of the run (None for
    an error row).
    """
    from ..simulate import simulate
    from ..verify import verify_run

    memo: dict[str, list] = {}

    def dchecks(spec):
        key = canonical_json([getattr(spec, k).model_dump(mode="json") for k in
                              ("guidance", "verify", "vessel", "path")])
        if key not in memo:
            memo[key] = verify_run(spec, design)
        return memo[key]

    try:
        trajs = simulate_many(specs, design)
    except Exception:  # noqa: BLE001 - isolate the culprit below
        trajs = []
        for s in specs:
            try:
                trajs.append(simulate(s, design))
            except Exception as exc:  # noqa: BLE001
                trajs.append(exc)
    _prefetch_tails(specs, design, trajs)
    out: list[dict] = []
    inputs: list[dict | None] = []
    for s, tr in zip(specs, trajs):
        inputs.append(None)
        if isinstance(tr, Exception):
            out.append(failure_metrics("error", f"simulate: {type(tr).__name__}: {tr}"))
            continue
        try:
            out.append(scenario_metrics(s, design, tr, dchecks(s),
                                        envelope=not defer_envelope))
        except Exception as exc:  # noqa: BLE001
            out.append(failure_metrics("error", f"verify: {type(exc).__name__}: {exc}"))
            continue
        if defer_envelope and s.verify.envelope:
            inputs[-1] = dict({k: tr[k] for k in ENVELOPE_SIGNALS},
                              s_start=float(tr["s"][0]) if len(tr["s"]) else None)
    return (out, inputs) if defer_envelope else out


def _prefetch_tails(specs: list[Spec], design, trajs: list) -> None:
    """The nominal flow at the tails of a chunk's runs in one evaluation of the loop
    (:func:`pfctl.verify.linear_bound.prefetch_tail_flows`), for the tail bound of each
    run's verify (which takes exactly these rows, or evaluates its own inputs): the
    continuous ``feedforward`` runs of the chunk's one nominal loop."""
    from ..verify.linear_bound import nominal_loop, prefetch_tail_flows, tail_inputs, tail_mask

    loop, runs = None, []
    for s, tr in zip(specs, trajs):
        if (isinstance(tr, Exception) or s.simulation.law != "feedforward"
                or s.simulation.sample_time > 0 or len(tr["t"]) < 2):
            continue
        try:
            lp = nominal_loop(s, design)
            if loop is not None and lp is not loop:
                continue
            inp = tail_inputs(lp, tr.data, tail_mask(tr["t"]))
        except Exception:  # noqa: BLE001 - verify meets it and reports it
            continue
        loop = lp
        if inp is not None:
            runs.append((inp[2], inp[8]))
    if loop is not None:
        prefetch_tail_flows(loop, runs)


def finish_envelope(spec: Spec, design, row: dict, run: dict | None) -> dict:
    """A row of a chunk run with the envelope check deferred, completed with it now that
    ``design`` carries its envelope level: the check of :func:`verify_run`, on the same
    signals (``run``: :data:`ENVELOPE_SIGNALS` of the trajectory, the start's closest
    point its ``s[0]`` = the spec's), and ``verify_status`` / ``failed_check`` as if it
    had been run in place (it is verify's last check)."""
    from ..verify import FAIL, Status
    from ..verify.run import check_envelope

    if run is None:
        return row
    sim = dict(run)
    s_start = sim.pop("s_start")
    try:
        c = check_envelope(_coarse(spec), design, sim, s_start=s_start)
    except Exception as exc:  # noqa: BLE001 - as chunk_task's verify failure
        return failure_metrics("error", f"verify: {type(exc).__name__}: {exc}")
    row = dict(row)
    rank = ("pass", "bounded", "fail")
    row["verify_status"] = Status(max(str(row["verify_status"]), str(c.status),
                                      key=rank.index))
    if c.status == FAIL and row.get("failed_check") is None:
        row["failed_check"] = c.name
    return row


def _specs(recipe: Recipe, values: list[dict], hashes: list[str]):
    """The specs a worker builds (None where it fails) and the error rows of those."""
    specs: list[Spec | None] = []
    errors: list[dict | None] = []
    for v, h in zip(values, hashes):
        try:
            sp = recipe.spec(v)
            ok = scenario_hash(sp, recipe.code) == h
        except Exception as exc:  # noqa: BLE001 - one row, not the chunk
            specs.append(None)
            errors.append(failure_metrics("error", f"worker spec: {type(exc).__name__}: "
                                          f"{exc}"))
            continue
        specs.append(sp if ok else None)
        errors.append(None if ok else failure_metrics(
            "error", "worker spec: the spec built from the scenario's values is not the "
            "expansion's (hash)"))
    return specs, errors


def envelope_rows_task(recipe: Recipe, values: list[dict], hashes: list[str], design,
                       rows: list[dict], inputs: list, shipped=None) -> list[dict]:
    """The rows of a chunk run with ``defer_envelope``, completed with the envelope check
    (:func:`finish_envelope`) once ``design`` carries its envelope level (``shipped``: as
    :func:`values_task`'s)."""
    specs, _ = _specs(recipe, values, hashes)
    _adopt_first(design, specs, shipped)
    return [r if sp is None else finish_envelope(sp, design, r, run)
            for sp, r, run in zip(specs, rows, inputs)]


def _adopt_first(design, specs: list, shipped) -> None:
    sp = next((s for s in specs if s is not None), None)
    if shipped is not None and sp is not None and design is not None:
        adopt_envelope(design, sp, shipped)


def values_task(recipe: Recipe, values: list[dict], hashes: list[str], design,
                defer_envelope: bool = False, shipped=None):
    """:func:`chunk_task` of scenarios given by their varied values: what the runner sends
    (a recipe and ~0.1 kB per scenario instead of ~1.5 kB of pickled spec, which a Dask
    scheduler holds for every task in flight). The worker builds each spec
    (:meth:`pfctl.sweep.expand.Recipe.spec`) and checks that it hashes to the scenario's
    hash (the expansion's spec); a mismatch is an error row, never another scenario's
    result. ``defer_envelope``: as :func:`chunk_task`'s, ``(rows, inputs)``. ``shipped``:
    the design's envelope from :func:`level_task`, adopted (:func:`adopt_envelope`)."""
    specs, out = _specs(recipe, values, hashes)
    _adopt_first(design, specs, shipped)
    inputs: list = [None] * len(values)
    where = [i for i, sp in enumerate(specs) if sp is not None]
    res = chunk_task([specs[i] for i in where], design, defer_envelope) if where else (
        ([], []) if defer_envelope else [])
    rows, runs = res if defer_envelope else (res, [None] * len(where))
    for i, r, run in zip(where, rows, runs):
        out[i], inputs[i] = r, run
    return (out, inputs) if defer_envelope else out
