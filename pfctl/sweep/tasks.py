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
    """Import the modules a task needs, once per worker process (pool initializer)."""
    from .. import ode_jit, simulate, verify  # noqa: F401
    from ..design import synthesis  # noqa: F401
    from ..verify import residual_jit

    ode_jit.warm()  # numba's on-disk cache: ~0.5 s once per worker
    residual_jit.warm()


def design_task(spec: Spec):
    """Synthesize one design: ``(Design, None)`` or ``(None, (status, reason))``.

    As ``pfctl design`` does, the design carries the envelope's level limits
    (:func:`pfctl.envelope.design_attrs`, with ``verify.envelope`` on): the level search
    runs once here instead of once in every worker process that verifies a run of it
    (``envelope_of`` memoizes per process only); verify evaluates the bound at the stored
    level, the same level."""
    from dataclasses import replace

    from .. import envelope
    from ..design.synthesis import synthesize

    try:
        d = synthesize(spec)
        extra = envelope.design_attrs(d, spec)
        return (replace(d, attrs={**d.attrs, **extra}) if extra else d), None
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


def scenario_metrics(spec: Spec, design, traj, design_checks) -> dict:
    """The result columns of one simulated scenario, from :func:`verify_run`.

    ``design_checks``: the run-independent checks of :func:`verify_run` for this design
    and spec at full resolution (computed once per design); the trajectory checks come
    from ``verify_run`` on the in-memory results.
    """
    from ..verify import FAIL, overall, verify_run

    checks = verify_run(_coarse(spec), design, traj.data, traj.attrs, run_only=True,
                        trusted=True)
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
    return dict(status=traj.attrs["status"], reason=traj.attrs["message"],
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
    from ..simulate import simulate
    from ..verify import verify_run

    memo: dict[str, list] = {}

    def dchecks(spec):
        key = canonical_json([spec.model_dump(mode="json")[k] for k in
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


def values_task(recipe: Recipe, values: list[dict], hashes: list[str], design) -> list[dict]:
    """:func:`chunk_task` of scenarios given by their varied values: what the runner sends
    (a recipe and ~0.1 kB per scenario instead of ~1.5 kB of pickled spec, which a Dask
    scheduler holds for every task in flight). The worker builds each spec
    (:meth:`pfctl.sweep.expand.Recipe.spec`) and checks that it hashes to the scenario's
    hash (the expansion's spec); a mismatch is an error row, never another scenario's
    result."""
    specs, where, out = [], [], [None] * len(values)
    for i, (v, h) in enumerate(zip(values, hashes)):
        try:
            sp = recipe.spec(v)
            ok = scenario_hash(sp, recipe.code) == h
        except Exception as exc:  # noqa: BLE001 - one row, not the chunk
            out[i] = failure_metrics("error", f"worker spec: {type(exc).__name__}: {exc}")
            continue
        if not ok:
            out[i] = failure_metrics("error", "worker spec: the spec built from the "
                                     "scenario's values is not the expansion's (hash)")
            continue
        specs.append(sp)
        where.append(i)
    for i, res in zip(where, chunk_task(specs, design) if specs else []):
        out[i] = res
    return out
