"""Batch studies (pfctl.sweep, pfctl.batch): expansion, caching, resume, failures, engines.

Real designs (picos), real HDF5 files, a real Dask scheduler and worker on loopback.
Runs are shortened (t_final) to keep the module fast.
"""

from __future__ import annotations

import csv
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pfctl import sweep
from pfctl.errors import SpecError

ROOT = Path(__file__).resolve().parents[1]
CIRCLE = ROOT / "configs" / "paper_circle.yaml"


def study_file(directory: Path, text: str, name="study.yaml") -> Path:
    """A study beside a copy of paper_circle.yaml (so ``base`` is relative)."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "base.yaml").write_text(CIRCLE.read_text(), encoding="utf-8")
    p = directory / name
    p.write_text(text, encoding="utf-8")
    return p


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


SMALL_MC = """
base: base.yaml
set:
  simulation.t_final: 60.0
  simulation.plant.model: truth
monte_carlo:
  samples: 6
  seed: {seed}
  parameters:
    simulation.plant.D_scale[1]: {{dist: uniform, low: 0.8, high: 1.2}}
    simulation.plant.current.speed: {{dist: normal, mean: 0.0, std: 0.1}}
    simulation.initial.psi_deg: {{dist: uniform, low: -20.0, high: 20.0}}
batch_size: 3
"""


# --------------------------------------------------------------------------- expansion
def test_grid_expansion_dotted_paths_tuple_components_ranges_and_degrees(tmp_path):
    p = study_file(tmp_path, """
base: base.yaml
grid:
  simulation.plant.D_scale[1]: [0.9, 1.1]
  simulation.initial.psi_deg: {start: 0.0, stop: 90.0, num: 3}
  simulation.controller: [kaminer, ilos_pid]
set:
  simulation.plant.model: truth
""")
    st = sweep.load_study(p)
    scs = sweep.expand(st)
    assert len(scs) == 2 * 3 * 2
    first = scs[0].spec.simulation
    assert first.plant.D_scale == (1.0, 0.9, 1.0) and first.plant.model == "truth"
    assert scs[-1].spec.simulation.plant.D_scale == (1.0, 1.1, 1.0)
    # first axis slowest, last fastest
    assert [s.values["simulation.controller"] for s in scs[:2]] == ["kaminer", "ilos_pid"]
    assert [s.values["simulation.initial.psi_deg"] for s in scs[:6:2]] == [0.0, 45.0, 90.0]
    assert scs[2].spec.simulation.initial.psi == pytest.approx(np.pi / 4)
    # everything else is the base spec
    assert scs[0].spec.guidance == st.base.guidance and scs[0].spec.path == st.base.path
    # one design for all: only simulation fields vary
    assert len({s.design for s in scs}) == 1
    assert len({s.hash for s in scs}) == len(scs)


@pytest.mark.parametrize("body, key", [
    ("grid: {guidance.K3: [1.0]}", "grid.guidance.K3"),
    ("grid:\n  simulation.plant.D_scale[3]: [1.0]", "grid.simulation.plant.D_scale[3]"),
    ("grid: {guidance.K2: [-1.0]}", "guidance.K2"),
    ("grid: {guidance.K2: [0.1, 0.1]}", "grid.guidance.K2"),
    ("monte_carlo: {samples: 3, seed: 0, parameters: {path.direction: "
     "{dist: uniform, low: 0.0, high: 1.0}}}", "path.direction"),
    ("monte_carlo: {samples: 3, seed: 0, parameters: {guidance.K2: "
     "{dist: gamma, low: 0.0, high: 1.0}}}", "monte_carlo.parameters.guidance.K2"),
    ("grdi: {guidance.K2: [0.1]}", "grdi"),
    ("grid: {guidance.K2: {start: 0.1, stop: 0.2}}", "grid.guidance.K2"),
])
def test_bad_study_files_are_one_line_and_exit_2(tmp_path, cli, body, key):
    p = study_file(tmp_path, "base: base.yaml\n" + body + "\n")
    r = cli("sweep", p, "--out", tmp_path / "out")
    assert r.exit_code == 2, r.stdout + r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("pfctl: error: ")
    assert key in err
    assert not (tmp_path / "out" / "scenarios").exists()


def test_missing_base_is_exit_2(tmp_path, cli):
    p = tmp_path / "study.yaml"
    p.write_text("base: nowhere.yaml\ngrid: {guidance.K2: [0.1]}\n")
    r = cli("sweep", p)
    assert r.exit_code == 2 and "nowhere.yaml" in r.stderr


def test_seed_reproducibility(tmp_path):
    a = sweep.expand(sweep.load_study(study_file(tmp_path / "a", SMALL_MC.format(seed=7))))
    b = sweep.expand(sweep.load_study(study_file(tmp_path / "b", SMALL_MC.format(seed=7))))
    c = sweep.expand(sweep.load_study(study_file(tmp_path / "c", SMALL_MC.format(seed=8))))
    assert [s.values for s in a] == [s.values for s in b]
    assert [s.hash for s in a] == [s.hash for s in b]
    assert [s.values for s in a] != [s.values for s in c]
    # each parameter has its own stream: adding one leaves the others unchanged
    text = SMALL_MC.format(seed=7).replace(
        "    simulation.initial.psi_deg:",
        "    simulation.initial.y: {dist: uniform, low: -5.0, high: 5.0}\n"
        "    simulation.initial.psi_deg:")
    d = sweep.expand(sweep.load_study(study_file(tmp_path / "d", text)))
    key = "simulation.plant.D_scale[1]"
    assert [s.values[key] for s in d] == [s.values[key] for s in a]


# --------------------------------------------------------------------------- runs
def test_mc_table_reproducible_with_invalid_sample_rows(tmp_path):
    runs = []
    for name in ("r1", "r2"):
        p = study_file(tmp_path / name, SMALL_MC.format(seed=3))
        s = sweep.run_study(p, tmp_path / name / "out", workers=1, progress=False)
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
    s = sweep.run_study(p, out, workers=1, progress=False)
    assert s["run"] == 4 and s["designs_solved"] == 2
    rows = read_csv(out / "table.csv")
    by = {(r["design.input_bound.fraction"], r["simulation.initial.psi_deg"]): r for r in rows}
    ok, away = by[("0.5", "0.0")], by[("0.5", "180.0")]
    assert ok["status"] == "completed"
    # divergence: heading away from the circle, |y1| passes the limit
    assert away["status"] == "diverged" and "exceeded 352 m" in away["reason"]
    assert away["verify_status"] == "fail"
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
    s2 = sweep.run_study(p, out, workers=1, progress=False)
    assert s2["run"] == 0 and s2["already_done"] == 4 and s2["designs_solved"] == 0
    assert snapshot(out / "scenarios") == before
    assert read_csv(out / "table.csv") == rows

    # a new simulation value reuses the cached design (differs only in simulation fields)
    p.write_text(text.replace("[0.0, 180.0]", "[0.0, 180.0, 10.0]"))
    s3 = sweep.run_study(p, out, workers=1, progress=False)
    assert s3["run"] == 2 and s3["designs_solved"] == 0 and s3["designs_cached"] == 2
    assert len(list((out / "designs").iterdir())) == 2


def test_interrupted_study_resumes_without_loss_or_duplicates(tmp_path, pfctl_exe):
    p = study_file(tmp_path, """
base: base.yaml
set:
  simulation.t_final: 150.0
grid:
  simulation.initial.y: [-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0, 80.0]
batch_size: 1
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
            if len(done) >= 2 or proc.poll() is not None:
                break
            time.sleep(0.05)
    finally:
        proc.kill()
        proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
    finished = {f.stem for f in (out / "scenarios").glob("*.json")}
    assert 2 <= len(finished) < 8, "the sweep was to be killed part-way"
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
    assert {f.stem for f in (out / "scenarios").glob("*.json")} == set(hashes)
    assert all(r["status"] == "completed" for r in rows)
    assert not list((out / "scenarios").glob(".*.tmp"))


# --------------------------------------------------------------------------- engines
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """A real ``dask scheduler`` and ``dask worker`` on loopback, shut down afterwards."""
    dask = Path(sys.executable).parent / "dask"
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ)
    logs = [open(tmp_path / n, "w") for n in ("scheduler.log", "worker.log")]
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], stdout=logs[0],
                              stderr=subprocess.STDOUT, env=env)]
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        procs.append(subprocess.Popen(
            [str(dask), "worker", addr, "--nworkers", "1", "--nthreads", "1",
             "--host", "127.0.0.1", "--no-dashboard", "--local-directory",
             str(tmp_path / "worker")], stdout=logs[1], stderr=subprocess.STDOUT, env=env))
        from distributed import Client

        with Client(addr, timeout="30s") as c:
            c.wait_for_workers(1, timeout=60)
        yield addr
    finally:
        for pr in reversed(procs):
            pr.send_signal(signal.SIGINT)
        for pr in reversed(procs):
            try:
                pr.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pr.kill()
                pr.wait(timeout=10)
        for f in logs:
            f.close()


def test_dask_scheduler_gives_the_local_table(tmp_path, dask_cluster):
    text = """
base: base.yaml
set:
  simulation.t_final: 60.0
  simulation.plant.model: truth
grid:
  guidance.K2: [0.03, 0.05]
  simulation.plant.D_scale[1]: [0.8, 1.2]
batch_size: 1
"""
    p = study_file(tmp_path, text)
    local = sweep.run_study(p, tmp_path / "local", workers=2, progress=False)
    remote = sweep.run_study(p, tmp_path / "dask", scheduler=dask_cluster, progress=False)
    assert local["run"] == remote["run"] == 4 and remote["designs_solved"] == 2
    a, b = read_csv(tmp_path / "local" / "table.csv"), read_csv(tmp_path / "dask" / "table.csv")
    assert [r["scenario"] for r in a] == [r["scenario"] for r in b]
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for k in ra:
            try:
                x, y = float(ra[k]), float(rb[k])
            except ValueError:
                assert ra[k] == rb[k], k
            else:
                assert x == pytest.approx(y, rel=1e-7, abs=1e-9), k
    assert (tmp_path / "dask" / "heatmap.png").exists()


def test_unreachable_scheduler_is_one_line(tmp_path, cli):
    p = study_file(tmp_path, "base: base.yaml\ngrid: {guidance.K2: [0.03]}\n")
    r = cli("sweep", p, "--out", tmp_path / "out", "--scheduler",
            f"tcp://127.0.0.1:{_free_port()}")
    assert r.exit_code == 2 and "cannot connect to the Dask scheduler" in r.stderr


# --------------------------------------------------------------------------- batch engine
def test_batched_agrees_with_one_at_a_time():
    """A few scenarios (nominal, truth plant with current, the baseline) through
    pfctl.batch and through pfctl.simulate.simulate: final |y1| within 1e-6 m and V1
    within 1e-6 relative (measured: ~1e-9)."""
    from pfctl.batch import simulate_batch
    from pfctl.design.synthesis import synthesize
    from pfctl.io.yamlspec import load_spec
    from pfctl.simulate import simulate
    from pfctl.spec import Spec

    base, _ = load_spec(CIRCLE)
    d = synthesize(base)
    specs = []
    for plant, ctrl, y0 in [
            (dict(model="nominal"), "kaminer", 0.0),
            (dict(model="truth", M_scale=(1.2, 0.85, 1.1), D_scale=(0.8, 1.15, 0.9),
                  current=dict(speed=0.25, direction=2.0)), "kaminer", 40.0),
            (dict(model="truth", M_scale=(0.9, 1.1, 0.8), D_scale=(1.2, 0.9, 1.1),
                  current=dict(speed=0.1, direction=-1.0)), "kaminer", -60.0),
            (dict(model="truth", D_scale=(1.1, 0.9, 1.0),
                  current=dict(speed=0.2, direction=1.0)), "ilos_pid", 20.0)]:
        data = base.model_dump()
        data["simulation"].update(t_final=200.0, controller=ctrl, plant=plant)
        data["simulation"]["initial"]["y"] = y0
        specs.append(Spec.model_validate(data))
    batched = simulate_batch(specs, d)
    for s, b in zip(specs, batched):
        a = simulate(s, d)
        assert b.attrs["status"] == a.attrs["status"] == "completed"
        assert b.attrs["integrator_nfev"] == a.attrs["integrator_nfev"]
        assert set(b.data) == set(a.data)
        for k in a.data:
            assert b.data[k].shape == a.data[k].shape, k
        y_a, y_b = abs(a["errors"][-1, 1]), abs(b["errors"][-1, 1])
        assert y_b == pytest.approx(y_a, rel=1e-6, abs=1e-6)
        if s.simulation.controller == "kaminer":
            assert b["V1"][-1] == pytest.approx(a["V1"][-1], rel=1e-6)
        else:
            assert np.all(np.isnan(b["V1"])) and np.all(np.isnan(a["V1"]))


def test_row_checks_equal_a_full_verify_run():
    """The table's checks (design checks once per design, trajectory checks with the
    coarsest verify grid) are exactly those of a full verify_run of each scenario."""
    from pfctl.batch import simulate_batch
    from pfctl.design.synthesis import synthesize
    from pfctl.verify import overall, verify_run

    st = sweep.load_study(ROOT / "configs" / "sweep_mc.yaml")
    scs = sweep.expand(st)[:3]
    specs = []
    for sc in scs:
        data = sc.spec.model_dump()
        data["simulation"]["t_final"] = 120.0
        specs.append(type(sc.spec).model_validate(data))
    d = synthesize(specs[0])
    dchecks = verify_run(specs[0], d)
    for s, tr in zip(specs, simulate_batch(specs, d)):
        full = verify_run(s, d, tr.data, tr.attrs)
        row = sweep.scenario_metrics(s, d, tr, dchecks)
        names = {c.name for c in dchecks}
        combined = dchecks + [c for c in verify_run(sweep._coarse(s), d, tr.data, tr.attrs)
                              if c.name not in names]
        assert [c.to_dict() for c in combined] == [c.to_dict() for c in full]
        assert row["verify_status"] == overall(full)
        perf = {c.name: c for c in full}["performance"].detail
        assert row["final_abs_y1"] == perf["final_abs_y1"]
        assert row["v1_check"] == {c.name: c for c in full}["V1 along trajectory"].status


def test_vectorized_coriolis_matches_truth_plant():
    from pfctl import vessel
    from pfctl.batch import coriolis

    ves = vessel.supply_vessel()
    tr = vessel.truth_plant(ves, (1.1, 0.9, 1.2), (1.0, 1.0, 1.0), np.zeros(2))
    nu = np.random.default_rng(0).normal(size=(50, 3)) * [2.0, 0.5, 0.02]
    got = coriolis(nu, tr.M_RB[0, 0], tr.M_RB[1, 2], tr.M_A[0, 0], tr.M_A[1, 1],
                   tr.M_A[1, 2])
    want = np.array([tr.coriolis(x) for x in nu])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-6)


def test_benchmark_reports_both_rates():
    b = sweep.benchmark(n=4)
    assert b["scenarios"] == 4
    assert b["batched_per_s"] > 0 and b["one_at_a_time_per_s"] > 0
    assert b["ratio"] == pytest.approx(b["batched_per_s"] / b["one_at_a_time_per_s"])
    assert b["max_final_y1_difference_m"] < 1e-6


def test_progress_only_on_a_tty():
    import io

    class Tty(io.StringIO):
        def isatty(self):
            return True

    quiet = io.StringIO()
    p = sweep.Progress(10, 2, True, quiet)
    p.update(3)
    p.close()
    assert quiet.getvalue() == ""
    tty = Tty()
    p = sweep.Progress(10, 2, True, tty)
    p.update(3)
    p.close()
    line = tty.getvalue()
    assert "5/10" in line and "scenarios/s" in line and "ETA" in line
    off = Tty()
    p = sweep.Progress(10, 2, False, off)  # --quiet
    p.update(3)
    assert off.getvalue() == ""


def test_expand_refuses_two_keys_for_one_field(tmp_path):
    p = study_file(tmp_path, """
base: base.yaml
grid:
  simulation.initial.psi: [0.0]
  simulation.initial.psi_deg: [10.0]
""")
    with pytest.raises(SpecError, match="simulation.initial.psi_deg: the same field as"):
        sweep.expand(sweep.load_study(p))
