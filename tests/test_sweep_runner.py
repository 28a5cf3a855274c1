"""Runs of studies (pfctl.sweep.runner, store, table): tables, the design cache, resume.

Real designs (picos), real HDF5 files, real subprocesses for the kills.
"""

from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest
from sweep_helpers import SMALL_MC, read_csv, study_file

from pfctl import sweep

pytestmark = pytest.mark.slow  # end-to-end: designs, runs, compiles (make test runs it)


@pytest.mark.slow
def test_mc_table_reproducible_with_invalid_sample_rows(tmp_path):
    runs = []
    for name in ("r1", "r2"):
        p = study_file(tmp_path / name, SMALL_MC.format(seed=3))
        s = sweep.run_study(p, tmp_path / name / "out", workers=1)
        runs.append((s, (tmp_path / name / "out" / "table.csv").read_text()))
    assert runs[0][1] == runs[1][1]
    rows = read_csv(tmp_path / "r1" / "out" / "table.csv")
    assert len(rows) == 6 and [r["sample"] for r in rows] == [str(i) for i in range(6)]
    speeds = [float(r["simulation.plant.current.speed"]) for r in rows]
    assert any(v < 0 for v in speeds), "seed 3 must draw a negative current speed"
    for r, v in zip(rows, speeds):
        if v < 0:  # an invalid sampled spec is a row with its reason, not a crash
            assert r["status"] == "invalid" and "current.speed" in r["reason"]
        else:
            assert r["status"] == "completed" and float(r["t_end"]) == 60.0
            assert r["verify_status"] in ("pass", "bounded", "fail")
            assert float(r["final_abs_y1"]) >= 0
    # the HDF5 table holds the same rows
    t = sweep.read_table(tmp_path / "r1" / "out" / "table.h5")
    assert list(t["scenario"]) == [r["scenario"] for r in rows]
    np.testing.assert_allclose(
        t["simulation.plant.D_scale[1]"],
        [float(r["simulation.plant.D_scale[1]"]) for r in rows], rtol=0, atol=0)
    for f in ("histograms.png", "ecdf.png"):
        assert (tmp_path / "r1" / "out" / f).stat().st_size > 1000


@pytest.mark.slow
def test_design_cache_resume_and_failure_rows(tmp_path, snapshot):
    text = """
base: base.yaml
set:
  simulation.t_final: 40.0
  simulation.max_cross_track: 352.0
  design.objective: feasible
  design.decay_rate: 0.1
grid:
  design.input_bound.fraction: [0.5, 1.0e-3]
  simulation.initial.psi_deg: [0.0, 180.0]
"""
    p = study_file(tmp_path, text)
    out = tmp_path / "out"
    s = sweep.run_study(p, out, workers=1)
    assert s["run"] == 4 and s["designs_solved"] == 2
    rows = read_csv(out / "table.csv")
    by = {(r["design.input_bound.fraction"], r["simulation.initial.psi_deg"]): r for r in rows}
    ok, away = by[("0.5", "0.0")], by[("0.5", "180.0")]
    assert ok["status"] == "completed"
    # divergence: heading away from the circle, |y1| passes the limit
    assert away["status"] == "diverged" and "exceeded 352 m" in away["reason"]
    assert away["verify_status"] == "fail"
    # the first failing check is named (a check of verify's), none on a row that passes
    assert away["failed_check"] != ""
    assert (ok["failed_check"] == "") == (ok["verify_status"] != "fail")
    # infeasible design: both of its scenarios are rows with the reason
    for psi in ("0.0", "180.0"):
        r = by[("0.001", psi)]
        assert r["status"] == "infeasible" and "C.2 infeasible" in r["reason"]
        assert r["final_abs_y1"] == "" and r["verify_status"] == "not run"
    # design cache: the two scenarios of a design share one file; the failure is kept too
    designs = sorted(f.name for f in (out / "designs").iterdir())
    assert len(designs) == 2 and sum(f.endswith(".h5") for f in designs) == 1
    assert ok["design"] == away["design"] and f"{ok['design']}.h5" in designs

    # rerun: no work, no scenario file written
    before = snapshot(out / "scenarios")
    s2 = sweep.run_study(p, out, workers=1)
    assert s2["run"] == 0 and s2["already_done"] == 4 and s2["designs_solved"] == 0
    assert snapshot(out / "scenarios") == before
    assert read_csv(out / "table.csv") == rows

    # a new simulation value reuses the cached design (differs only in simulation fields)
    p.write_text(text.replace("[0.0, 180.0]", "[0.0, 180.0, 10.0]"))
    s3 = sweep.run_study(p, out, workers=1)
    assert s3["run"] == 2 and s3["designs_solved"] == 0 and s3["designs_cached"] == 2
    assert len(list((out / "designs").iterdir())) == 2


def _chunk_hashes(out):
    import json

    got = []
    for f in (out / "scenarios").glob("*.json"):
        got += [r["scenario"] for r in json.loads(f.read_text())["records"]]
    return got


@pytest.mark.slow
def test_interrupted_study_resumes_without_loss_or_duplicates(tmp_path, pfctl_exe):
    """SIGKILL part-way; the rerun does only what is missing, and its table is
    byte-identical to the table of an uninterrupted run (a chunk is stored whole or not
    at all, and a lost chunk is re-run with the same scenarios)."""
    p = study_file(tmp_path, """
base: base.yaml
set:
  simulation.t_final: 150.0
grid:
  simulation.initial.y: [-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0, 80.0]
batch_size: 2
""")
    out = tmp_path / "out"
    proc = subprocess.Popen([str(pfctl_exe), "-q", "sweep", str(p), "--out", str(out),
                             "--workers", "1"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            done = list((out / "scenarios").glob("*.json")) if (out / "scenarios").exists() \
                else []
            if len(done) >= 1 or proc.poll() is not None:
                break
            time.sleep(0.05)
    finally:
        proc.kill()
        proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
    finished = _chunk_hashes(out)
    assert 2 <= len(finished) < 8, "the sweep was to be killed part-way"
    assert len(finished) % 2 == 0, "chunks are stored whole"
    assert not (out / "table.csv").exists()
    # rerun (a fresh process, as a user would): only the missing scenarios are run
    r = subprocess.run([str(pfctl_exe), "sweep", str(p), "--out", str(out), "--workers",
                        "1"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (f"8 scenarios ({8 - len(finished)} run, {len(finished)} already done)"
            in r.stdout)
    rows = read_csv(out / "table.csv")
    hashes = [r["scenario"] for r in rows]
    assert len(rows) == 8 and len(set(hashes)) == 8
    assert sorted(_chunk_hashes(out)) == sorted(hashes)
    assert all(r["status"] == "completed" for r in rows)
    assert not list((out / "scenarios").glob(".*.tmp"))
    # an uninterrupted run gives the same bytes
    whole = tmp_path / "whole"
    sweep.run_study(p, whole, workers=1)
    assert (whole / "table.csv").read_bytes() == (out / "table.csv").read_bytes()


def test_lost_chunk_is_rerun_whole_and_bit_identical(tmp_path):
    """A chunk file lost (a kill while it was being written leaves none: the write is
    atomic) is re-run with all of its scenarios; the table is byte-identical."""
    p = study_file(tmp_path, SMALL_MC.format(seed=4))
    out = tmp_path / "out"
    sweep.run_study(p, out, workers=1)
    before = (out / "table.csv").read_bytes()
    files = sorted((out / "scenarios").glob("*.json"))
    assert len(files) >= 2  # one write per chunk (batch_size 3), not per scenario
    files[0].unlink()
    s = sweep.run_study(p, out, workers=1)
    assert 0 < s["run"] <= 3 and s["already_done"] == 6 - s["run"]
    assert (out / "table.csv").read_bytes() == before


def test_plan_chunks_is_fixed_by_the_study_not_by_what_is_done(tmp_path):
    st = sweep.load_study(study_file(tmp_path, SMALL_MC.format(seed=3)))
    scs = sweep.expand(st)
    plan = list(sweep.plan_chunks(scs, set(), 2, group=lambda spec: "all"))
    valid = [s for s in scs if s.invalid is None]
    invalid = [s for s in scs if s.invalid is not None]
    assert [len(c.scenarios) for c in plan if not c.invalid] == \
        [len(valid[i:i + 2]) for i in range(0, len(valid), 2)]
    assert [s.hash for c in plan if not c.invalid for s in c.scenarios] == \
        [s.hash for s in valid]
    assert [s.hash for c in plan if c.invalid for s in c.scenarios] == \
        [s.hash for s in invalid]
    # done scenarios drop out of their chunk; the others keep their chunk (no re-packing)
    done = {valid[0].hash}
    again = [c for c in sweep.plan_chunks(scs, done, 2, group=lambda spec: "all")
             if not c.invalid]
    assert [s.hash for s in again[0].scenarios] == [valid[1].hash]
    assert [[s.hash for s in c.scenarios] for c in again[1:]] == \
        [[s.hash for s in c.scenarios] for c in plan if not c.invalid][1:]
    # generators in, generator out: nothing is expanded ahead
    assert iter(sweep.plan_chunks(iter(scs), set(), 2)) is not None


def test_progress_callback_and_bar_only_on_a_tty(tmp_path):
    import io

    from pfctl.cli import Progress

    calls = []
    p = study_file(tmp_path, SMALL_MC.format(seed=3))
    sweep.run_study(p, tmp_path / "out", workers=1,
                    on_progress=lambda done, total: calls.append((done, total)))
    assert calls[0] == (0, 6) and calls[-1] == (6, 6)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)

    class Tty(io.StringIO):
        def isatty(self):
            return True

    quiet = io.StringIO()
    bar = Progress(True, quiet)
    bar(2, 10)
    bar(5, 10)
    bar.close()
    assert quiet.getvalue() == ""
    tty = Tty()
    bar = Progress(True, tty)
    bar(2, 10)
    bar(5, 10)
    bar.close()
    line = tty.getvalue()
    assert "5/10" in line and "scenarios/s" in line and "ETA" in line
    off = Tty()
    bar = Progress(False, off)  # --quiet
    bar(5, 10)
    assert off.getvalue() == ""
