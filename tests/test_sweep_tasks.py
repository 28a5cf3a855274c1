"""Worker tasks (pfctl.sweep.tasks): the table's checks are those of a full verify run."""

from __future__ import annotations

import pytest
from sweep_helpers import ROOT

from pfctl import sweep
from pfctl.sweep import tasks


def _short_mc(n: int, **verify):
    """The study sweep_mc and its first ``n`` scenarios with their specs cut to 120 s
    (``verify`` keys set as given): ``(study, scenarios, specs)``."""
    st = sweep.load_study(ROOT / "configs" / "sweep_mc.yaml")
    scs = sweep.expand(st)[:n]
    specs = []
    for sc in scs:
        data = sc.spec.model_dump()
        data["simulation"]["t_final"] = 120.0
        data["verify"].update(verify)
        specs.append(type(sc.spec).model_validate(data))
    return st, scs, specs


def _assert_same(a, b, where="checks"):
    """``a == b`` for nested check dicts, numbers to 1e-12 relative, the rest exactly."""
    if isinstance(a, dict) and isinstance(b, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-12, abs=0.0, nan_ok=True), where
    else:
        assert a == b, where


@pytest.mark.slow
def test_row_checks_equal_a_full_verify_run():
    """The table's checks (design checks once per design, trajectory checks with the
    coarsest verify grid) are those of a full verify_run of each scenario: every text
    equal, every number to 1e-12 relative. ``min lambda(Q(p))`` is attained at the ends
    of ``p`` (``Q`` affine in ``p``, ``tasks._coarse``), which the coarse grid holds; where
    it is nearly flat in ``p`` (paper_circle's design has the same decay at both
    vertices) the full grid's interior points read it up to an ulp lower by rounding."""
    from pfctl.design.synthesis import synthesize
    from pfctl.simulate import simulate_many
    from pfctl.verify import overall, verify_run

    _, _, specs = _short_mc(3)
    d = synthesize(specs[0])
    dchecks = verify_run(specs[0], d)
    for s, tr in zip(specs, simulate_many(specs, d)):
        full = verify_run(s, d, tr.data, tr.attrs)
        row = sweep.scenario_metrics(s, d, tr, dchecks)
        names = {c.name for c in dchecks}
        combined = dchecks + [c for c in verify_run(tasks._coarse(s), d, tr.data, tr.attrs)
                              if c.name not in names]
        _assert_same([c.to_dict() for c in combined], [c.to_dict() for c in full])
        # what the task computes per scenario: the run's checks only (run_only)
        run_only = verify_run(tasks._coarse(s), d, tr.data, tr.attrs, run_only=True)
        _assert_same([c.to_dict() for c in dchecks + run_only], [c.to_dict() for c in full])
        assert row["verify_status"] == overall(full)
        perf = {c.name: c for c in full}["performance"].detail
        assert row["final_abs_y1"] == perf["final_abs_y1"]
        assert row["v1_check"] == {c.name: c for c in full}["V1 along trajectory"].status




@pytest.mark.slow
def test_design_task_stores_the_envelope_search_with_the_same_envelope():
    """design_task's design carries the envelope's level limits (so a worker does not
    search the level again; ``pfctl design`` leaves the search to verify), and the
    envelope found from them is the one the search gives without them."""
    from pfctl import envelope
    from pfctl.design.synthesis import synthesize

    st = sweep.load_study(ROOT / "configs" / "sweep_mc.yaml")
    spec = sweep.expand(st)[0].spec
    d, failure = tasks.design_task(spec)
    assert failure is None
    assert d.attrs["envelope_grid"] == spec.verify.envelope_grid
    assert envelope.stored_limits(d, spec.verify.envelope_grid) is not None
    bare = synthesize(spec)
    assert "envelope_limits" not in bare.attrs
    searched = envelope.envelope_of(bare, spec, use_stored=False)
    stored = envelope.envelope_of(d, spec)
    assert stored.to_dict() == searched.to_dict()


@pytest.mark.slow
def test_trusted_in_memory_verify_equals_the_recomputing_one():
    """verify_run(trusted=True), the sweep's in-memory path (recorded signals used as they
    are, the start's closest point from the run's s[0]), gives every check of the
    recomputing verify_run exactly, the envelope block too; only "recorded signals" says
    that it trusted them. A trajectory whose states were edited still fails the
    independent "closed-loop solution" check on the trusted path."""
    import numpy as np

    from pfctl.design.synthesis import synthesize
    from pfctl.simulate import simulate_many
    from pfctl.verify import verify_run

    _, _, specs = _short_mc(3, envelope=True)
    d = synthesize(specs[0])
    for s, tr in zip(specs, simulate_many(specs, d, compiled=True)):
        full = verify_run(s, d, tr.data, tr.attrs, run_only=True)
        trusted = verify_run(s, d, tr.data, tr.attrs, run_only=True, trusted=True)
        assert [c.name for c in full] == [c.name for c in trusted]
        for a, b in zip(full, trusted):
            if a.name == "recorded signals":
                assert b.status == "pass" and b.detail == {"trusted": True}
            else:
                assert a.to_dict() == b.to_dict(), a.name
        assert {c.name for c in trusted} >= {"envelope", "closed-loop solution"}
        # the current's phi_dot term from the recorded path errors: path_errors' numbers
        from pfctl.build import build
        from pfctl.verify.run import current_phi_dot_mismatch

        m = build(s)
        sim = dict(tr.data, kappa=m.path.curvature(tr.data["s"]))
        assert s.simulation.plant.current.speed > 0
        assert current_phi_dot_mismatch(s, sim, m.guidance, m.path, recorded=True) == \
            current_phi_dot_mismatch(s, sim, m.guidance, m.path)
    data = dict(tr.data)
    eta = np.array(data["eta"], float)
    eta[len(eta) // 2, 0] += 1.0  # a 1 m edit of one position
    data["eta"] = eta
    by = {c.name: c for c in verify_run(s, d, data, tr.attrs, run_only=True, trusted=True)}
    assert by["closed-loop solution"].status == "fail"


@pytest.mark.slow
def test_rows_with_the_envelope_check_deferred_equal_the_rows_in_place():
    """A chunk run on the synthesis alone (the envelope level still being searched) and
    completed by finish_envelope once the design is whole gives the rows of a chunk run
    on the whole design, bit for bit; without its envelope check a row would differ
    only in what that check decides."""
    from dataclasses import replace

    _, _, specs = _short_mc(3)
    synth, failure = tasks.synth_task(specs[0])
    extra, failure2 = tasks.envelope_task(synth, specs[0])
    assert failure is None and failure2 is None and "envelope_limits" in extra
    whole = replace(synth, attrs={**synth.attrs, **extra})
    in_place = tasks.chunk_task(specs, whole)
    rows, inputs = tasks.chunk_task(specs, synth, defer_envelope=True)
    assert all(i is not None for i in inputs)
    done = [tasks.finish_envelope(s, whole, r, i) for s, r, i in zip(specs, rows, inputs)]
    assert done == in_place


@pytest.mark.slow
def test_the_level_search_ships_the_envelope_verify_would_build(tmp_path):
    """level_task's envelope is the one verify builds in a worker from the stored design
    (read back from the store, as the workers get it): a worker adopts it (its key is
    that design's), rows with it equal rows without it, and an envelope shipped for
    another design is refused (verify then builds its own)."""
    from dataclasses import replace

    from pfctl.envelope import check as ec
    from pfctl.sweep.store import ResultStore

    st, scs, specs = _short_mc(2)
    synth, _ = tasks.synth_task(specs[0])
    extra, failure, shipped = tasks.level_task(synth, specs[0])
    assert failure is None and shipped is not None
    store = ResultStore(tmp_path, st.code)
    stored = store.put_design(scs[0].design, specs[0],
                              replace(synth, attrs={**synth.attrs, **extra}), None)
    ec._MEMO.clear()
    built = ec.envelope_of(stored, tasks._coarse(specs[0]))
    assert built.to_dict() == shipped[1].to_dict()
    rows = tasks.chunk_task(specs, stored)
    ec._MEMO.clear()
    assert tasks.adopt_envelope(stored, specs[0], shipped)
    assert ec.envelope_of(stored, tasks._coarse(specs[0])) is shipped[1]
    assert tasks.chunk_task(specs, stored) == rows
    other = replace(stored, P=stored.P * 1.01)
    assert not tasks.adopt_envelope(other, specs[0], shipped)
    assert not tasks.adopt_envelope(synth, specs[0], shipped)  # no stored level


def test_worker_warm_up_leaves_numba_to_the_warm_task():
    """The pool initializer imports the task modules but not numba's compiled code (the
    worker that takes the study's first design starts it sooner); warm_compiled loads
    the compiled engine and the compiled residual search, which verify then uses."""
    import subprocess
    import sys

    code = ("import sys\nfrom pfctl.sweep import tasks\ntasks.warm_up()\n"
            "print('numba' in sys.modules)\ntasks.warm_compiled()\n"
            "from pfctl.verify.residual_jit import active\nprint(active())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    pytest.importorskip("numba")
    assert out == ["False", "True"]


@pytest.mark.slow
def test_prefetched_tail_flows_are_the_per_run_flows():
    """A chunk evaluates the nominal flow at its runs' tails in one batch: each run's rows
    are the ones error_flow gives it alone, to the bit, and the chunk's rows (which use
    them) equal one scenario_metrics per run without the batch."""
    import numpy as np

    from pfctl.design.synthesis import synthesize
    from pfctl.verify import linear_bound as lb
    from pfctl.verify import verify_run

    _, _, specs = _short_mc(3)
    d = synthesize(specs[0])
    trs = tasks.simulate_many(specs, d)  # the engine chunk_task runs
    loop = lb.nominal_loop(specs[0], d)
    runs = []
    for tr in trs:
        inp = lb.tail_inputs(loop, tr.data, lb.tail_mask(tr["t"]))
        assert inp is not None
        runs.append((inp[2], inp[8]))
    assert len({s0 for s0, _ in runs}) == 3  # three targets in one evaluation
    lb.prefetch_tail_flows(loop, runs)
    for s0, xi in runs:
        got = lb._TAIL_FLOWS[(id(loop), s0, xi.tobytes())][1]
        ref = lb.error_flow(loop, s0)(xi, np.zeros((len(xi), 5)))
        assert np.array_equal(got, ref)
    rows = tasks.chunk_task(specs, d)
    assert not lb._TAIL_FLOWS  # each taken once
    dchecks = verify_run(specs[0], d)
    for s, tr, row in zip(specs, trs, rows):
        lb._TAIL_FLOWS.clear()
        alone = sweep.scenario_metrics(s, d, tr, dchecks)
        assert row["y1_tail_bound"] is not None
        assert row == alone
