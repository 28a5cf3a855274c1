"""verify trusts no number it can recompute (issue 17, D12, D14-D17).

Each test writes a real file as an attacker or a faulty tool would (unsealed h5py files,
edited datasets, swapped specs, scaled gains) and asserts that the named check fails.
"""

import dataclasses
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from pfctl import workflows
from pfctl.cli import app
from pfctl.io.hdf5 import USERBLOCK, read_sim, sha256_file, sha256_text
from pfctl.simulate import build_loop
from pfctl.trajectory import record
from pfctl.verify import verify_run
from pfctl.verify.checks import PASS, Check, json_safe
from pfctl.verify.recompute import state_rows

ROOT = Path(__file__).resolve().parents[1]
RUNNER = CliRunner()


@pytest.fixture(scope="module")
def circle(tmp_path_factory, circle_design):
    """The session's ``pfctl design`` of paper_circle, copied and simulated."""
    run = tmp_path_factory.mktemp("circle") / "run"
    shutil.copytree(circle_design, run)
    workflows.run_simulation(run, plot=False)
    return run


def by_name(report):
    return {c["name"]: c for c in report["checks"]}


def write_foreign_sim(path, data, attrs):
    """A sim.h5 made with h5py alone: no user block, no seal."""
    with h5py.File(path, "w") as f:
        g = f.create_group("sim")
        for k, v in data.items():
            g.create_dataset(k, data=np.asarray(v))
        for k, v in attrs.items():
            g.attrs[k] = json.dumps(v) if isinstance(v, (list, dict)) else v


def copy_run(src, dst):
    shutil.copytree(src, dst)
    return dst


def verify_cli(run):
    res = RUNNER.invoke(app, ["verify", str(run), "--json"])
    return res.exit_code, json.loads(res.output)


@pytest.mark.slow
def test_good_run_recomputes_identically(circle):
    checks, report = workflows.run_verify(circle)
    c = by_name(report)
    assert report["overall"] == "pass"
    assert c["recorded signals"]["status"] == "pass"
    assert c["recorded signals"]["detail"]["max_rel_difference"] <= 1e-12
    assert c["closed-loop solution"]["status"] == "pass"
    assert c["design vs spec"]["status"] == "pass"


def test_userblock_cut_and_y1_edited_fails(circle, tmp_path):
    """D16: the seal removed (a foreign file now), then y1 edited: verify reads it and
    the recomputed errors disagree."""
    run = copy_run(circle, tmp_path / "cut")
    raw = (run / "sim.h5").read_bytes()
    (run / "sim.h5").write_bytes(raw[USERBLOCK:])
    try:
        with h5py.File(run / "sim.h5", "r+") as f:
            f["sim/errors"][:, 1] = 0.0
    except OSError:  # this HDF5 cannot open a file whose user block was cut: rewrite it
        traj = read_sim(circle / "sim.h5")
        data = dict(traj.data)
        data["errors"] = data["errors"].copy()
        data["errors"][:, 1] = 0.0
        write_foreign_sim(run / "sim.h5", data, traj.attrs)
    code, report = verify_cli(run)
    assert code == 1
    c = by_name(report)
    assert c["recorded signals"]["status"] == "fail"
    assert "errors" in c["recorded signals"]["where"]


@pytest.mark.slow
def test_fabricated_sim_fails(circle, tmp_path):
    """D16: an h5py-made sim.h5 in which y1 goes to 0 at once and V1 is a ramp."""
    run = copy_run(circle, tmp_path / "fab")
    traj = read_sim(circle / "sim.h5")
    data = {k: np.array(v) for k, v in traj.data.items()}
    t = data["t"]
    data["errors"][1:, 1] = 0.0
    data["V1"] = data["V1"][0] * (1 - t / t[-1])
    data["V1dot"] = np.full_like(t, -data["V1"][0] / t[-1])
    write_foreign_sim(run / "sim.h5", data, traj.attrs)
    code, report = verify_cli(run)
    assert code == 1
    c = by_name(report)
    assert c["recorded signals"]["status"] == "fail"
    assert report["overall"] == "fail"


def _started_states(run):
    """``(loop, traj, X)`` of a run: its closed loop started at the first recorded state,
    the trajectory and a copy of the full state rows to edit."""
    spec, d, _ = workflows.load_run_design(run)
    traj = read_sim(run / "sim.h5")
    loop = build_loop(spec, d)
    X, _ = state_rows(loop, traj.data)
    return loop.started(X[0]), traj, X.copy()


@pytest.mark.slow
def test_consistent_fabrication_does_not_solve_the_loop(circle, tmp_path):
    """A smarter fabrication: the vessel put on the path from the second sample on and
    every signal derived from those states, so "recorded signals" agrees; the states do
    not solve the closed loop."""
    loop, traj, X = _started_states(circle)
    X[1:, 0:2] = traj.data["path_xy"][1:]
    rec = record(loop, [(traj.data["t"], X)])[0]
    run = copy_run(circle, tmp_path / "fab2")
    write_foreign_sim(run / "sim.h5", rec, traj.attrs)
    _, report = verify_cli(run)
    c = by_name(report)
    assert c["recorded signals"]["status"] == "pass"
    assert c["closed-loop solution"]["status"] == "fail"
    assert report["overall"] == "fail"


def test_eta_edited_between_samples_fails(circle):
    """One sample's position moved by 1 m, everything re-derived: the Simpson defect
    there is ~1e3 times the integrator's tolerance."""
    loop, traj, X = _started_states(circle)
    k = len(X) // 3
    X[k, 0] += 1.0
    rec = record(loop, [(traj.data["t"], X)])[0]
    spec, d, _ = workflows.load_run_design(circle)
    checks = {c.name: c for c in verify_run(spec, d, rec, traj.attrs)}
    assert checks["recorded signals"].status == "pass"
    sol = checks["closed-loop solution"]
    assert sol.status == "fail"
    t_where = float(sol.where.split("=")[1].split("..")[0])
    assert abs(t_where - traj.data["t"][k]) <= 1.0  # found at the edited sample


def test_swapped_tau_cmd_fails(circle):
    spec, d, _ = workflows.load_run_design(circle)
    traj = read_sim(circle / "sim.h5")
    sim = dict(traj.data)
    sim["tau_cmd"] = sim["tau_cmd"][:, [1, 0, 2]]
    checks = {c.name: c for c in verify_run(spec, d, sim, traj.attrs)}
    assert checks["recorded signals"].status == "fail"
    assert checks["recorded signals"].where.startswith("tau_cmd")


def test_edited_V1dot_is_not_used(circle):
    """Certification comes from the recomputed V1dot: a recorded V1dot made negative
    everywhere changes nothing but "recorded signals"."""
    spec, d, _ = workflows.load_run_design(circle)
    traj = read_sim(circle / "sim.h5")
    sim = dict(traj.data, V1dot=-np.abs(traj.data["V1dot"]) - 1.0)
    good = {c.name: c for c in verify_run(spec, d, traj.data, traj.attrs)}
    bad = {c.name: c for c in verify_run(spec, d, sim, traj.attrs)}
    assert bad["recorded signals"].status == "fail"
    assert bad["V1 along trajectory"].margin == good["V1 along trajectory"].margin


def swapped_spec_design(src_design, dst, text):
    """design.h5 rewritten by h5py (unsealed) with another embedded spec and its hash."""
    with h5py.File(src_design, "r") as f, h5py.File(dst, "w") as g:
        f.copy("design", g)
        g["design"].attrs["spec_yaml"] = text
        g["design"].attrs["spec_sha256"] = sha256_text(text)


@pytest.mark.slow
def test_design_with_swapped_spec_fails(circle, tmp_path):
    """D16: the embedded spec replaced by another config (same vessel and parameter range,
    so load_run_design accepts it), the sim.h5 hashes updated to match."""
    run = tmp_path / "swapped"
    run.mkdir()
    d = yaml.safe_load((ROOT / "configs" / "paper_circle.yaml").read_text())
    d["path"]["radius"] = 200.0
    d["guidance"]["K2"] = 0.05
    # without the envelope: its proof at the stored level, for the other law, was 3/4 of
    # the time, and the checks under test are the two below
    d.setdefault("verify", {})["envelope"] = False
    text = yaml.safe_dump(d)
    swapped_spec_design(circle / "design.h5", run / "design.h5", text)
    traj = read_sim(circle / "sim.h5")
    attrs = dict(traj.attrs, spec_sha256=sha256_text(text),
                 design_sha256=sha256_file(run / "design.h5"))
    write_foreign_sim(run / "sim.h5", traj.data, attrs)
    code, report = verify_cli(run)
    assert code == 1
    c = by_name(report)
    assert c["design vs spec"]["status"] == "fail"  # b1 (K2) and kappa_max (radius)
    assert "kappa_max" in c["design vs spec"]["summary"] or \
        any("kappa_max" in m for m in c["design vs spec"]["detail"]["mismatches"])
    assert c["recorded signals"]["status"] == "fail"  # errors against another circle


def test_scaled_gains_fail_design_vs_spec(circle):
    """Gains scaled by 1.5 by a faulty tool (W and K together, so K = W P still holds):
    C.2 may still hold (faster), but the input bound of the spec does not."""
    spec, d, _ = workflows.load_run_design(circle)
    scaled = dataclasses.replace(d, W=1.5 * d.W, K=1.5 * d.K)
    checks = {c.name: c for c in verify_run(spec, scaled)}
    chk = checks["design vs spec"]
    assert chk.status == "fail" and "input gain" in chk.summary
    assert chk.detail["input_gain"] == pytest.approx(1.5 * checks_gain(spec, d), rel=1e-9)


def checks_gain(spec, d):
    return {c.name: c for c in verify_run(spec, d)}["design vs spec"].detail["input_gain"]


def spec_with(tmp_path, name, edit):
    d = yaml.safe_load((ROOT / "configs" / "paper_circle.yaml").read_text())
    edit(d)
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def unchecked(spec, **vessel):
    """``spec`` with vessel values the spec checks now refuse (issue 17's input ranges):
    verify must still fail such a run, if a file made from one reaches it."""
    return spec.model_copy(update={"vessel": spec.vessel.model_copy(update=vessel)})


@pytest.mark.slow
def test_lagged_thrusters_that_never_reach_the_path_fail(circle):
    """D15: a 1e9 s thrust time constant: the thrusters never respond, most samples fall
    outside the certificate and |y1| stays large. Not a pass, whatever derivative_rtol."""
    from pfctl.simulate import simulate

    spec, d, _ = workflows.load_run_design(circle)
    spec = unchecked(spec, thruster_time_constant=1e9)
    v = spec.verify.model_copy(update={"derivative_rtol": 0.1})
    spec = spec.model_copy(update={"verify": v})
    tr = simulate(spec, d)
    checks = {c.name: c for c in verify_run(spec, d, tr.data, tr.attrs)}
    from pfctl.verify import overall

    assert overall(list(checks.values())) == "fail"
    assert checks["performance"].status == "fail"
    assert "does not converge" in checks["performance"].summary


@pytest.mark.slow
def test_tau_max_below_capacity_is_enforced(circle):
    """D12: the spec's tau_max below what the thrusters deliver: the run asks for more
    than tau_max and verify fails it, computed against the spec, not the file."""
    from pfctl import vessel as vessel_mod
    from pfctl.simulate import simulate

    spec, d, _ = workflows.load_run_design(circle)
    cap = vessel_mod.from_spec(spec.vessel).tau_max
    tr = simulate(spec, d)  # the run the thrusters deliver
    low = unchecked(spec, tau_max=tuple((0.2 * cap).tolist()))
    perf = {c.name: c for c in verify_run(low, d, tr.data, tr.attrs)}["performance"]
    assert perf.status == "fail"
    assert perf.detail["peak_force_over_capacity"] > 1.5  # against the spec's tau_max
    assert any("x tau_max" in p for p in perf.detail["problems"])


@pytest.mark.slow
@pytest.mark.parametrize("rate", [50.0, pytest.param(100.0, marks=pytest.mark.slow)])
def test_high_output_rate_passes_derivative_check(tmp_path, rate):
    """D14: the circle capture at 50 and 100 Hz output (allowed rates) passes; before,
    "V1dot vs numerical derivative" failed at 0.158 and 0.192 (limit 0.02)."""
    cfg = spec_with(tmp_path, "rate", lambda d: d["simulation"].update(output_rate=rate))
    run = tmp_path / "rate"
    workflows.run_design(cfg, run)
    workflows.run_simulation(run, plot=False)
    _, report = workflows.run_verify(run)
    c = by_name(report)
    assert c["V1dot vs numerical derivative"]["status"] == "pass", \
        c["V1dot vs numerical derivative"]["summary"]
    assert c["V1dot vs numerical derivative"]["detail"]["max_rel_error"] < 2e-3
    assert c["closed-loop solution"]["status"] == "pass"
    assert report["overall"] == "pass"


def test_derivative_window_is_what_fixes_d14(circle):
    """Mutation: without the integrator-step window around kinks (no statistics in the
    attributes) the 100 Hz run fails again, as it did. (At 50 Hz it no longer does: since
    the samples are the continuous extension, not the cubic Hermite of the step ends, the
    samples inside the step across the kink err by 9.8e-3 there, inside the 2e-2 limit;
    at 100 Hz by 7.4e-2.)"""
    from pfctl.design.synthesis import synthesize  # noqa: F401 (the design is reused)
    from pfctl.simulate import simulate
    from pfctl.verify.lyapunov import check_derivative

    spec, d, _ = workflows.load_run_design(circle)
    sim = spec.simulation.model_copy(update={"output_rate": 100.0})
    tr = simulate(spec.model_copy(update={"simulation": sim}), d)
    assert check_derivative(tr.data, 2e-2, tr.attrs).status == "pass"
    assert check_derivative(tr.data, 2e-2, {}).status == "fail"


@pytest.mark.slow
def test_json_is_strict(circle, tmp_path):
    """D17: no Infinity/NaN tokens in --json or verify.json; they are strings."""
    def refuse(tok):
        raise ValueError(f"non-JSON token {tok}")

    c = Check("x", PASS, float("inf"), "-", "s", {"a": float("-inf"), "b": [float("nan")],
                                                   "c": np.float64(np.inf)})
    assert json_safe(c.to_dict())["detail"] == {"a": "-inf", "b": ["nan"], "c": "inf"}
    assert c.to_dict()["margin"] == "inf"
    run = tmp_path / "literal"
    workflows.run_design(ROOT / "configs" / "paper_literal.yaml", run)
    workflows.run_simulation(run, plot=False)
    res = RUNNER.invoke(app, ["verify", str(run), "--json"])
    json.loads(res.output, parse_constant=refuse)
    json.loads((run / "verify.json").read_text(), parse_constant=refuse)
    json.loads((circle / "verify.json").read_text() if (circle / "verify.json").exists()
               else "{}", parse_constant=refuse)


def test_truncated_run_fails_performance(circle):
    """A run cut short (its last half dropped, status still "completed") fails."""
    spec, d, _ = workflows.load_run_design(circle)
    traj = read_sim(circle / "sim.h5")
    n = len(traj.data["t"]) // 2
    sim = {k: v[:n] for k, v in traj.data.items()}
    perf = {c.name: c for c in verify_run(spec, d, sim, traj.attrs)}["performance"]
    assert perf.status == "fail" and "before t_final" in perf.summary


def test_start_beyond_cross_track_limit_fails(circle):
    """D05 (verify side): a run whose |y1| exceeds max_cross_track at t = 0 fails."""
    spec, d, _ = workflows.load_run_design(circle)
    traj = read_sim(circle / "sim.h5")
    sim = spec.simulation.model_copy(update={"max_cross_track": 100.0})
    spec2 = spec.model_copy(update={"simulation": sim})
    perf = {c.name: c for c in verify_run(spec2, d, traj.data, traj.attrs)}["performance"]
    assert perf.status == "fail" and "max_cross_track" in perf.summary


def test_solution_defect_of_an_edit_scales_with_the_edit(circle):
    """The defect is linear in the size of an edit: 1 m gives ~1e3..1e4 x the
    integrator's tolerance (the limit is 1e3), 1 cm stays below it (not detectable at
    rtol 1e-6: the run's own accuracy there is ~1e-3 m)."""
    spec, d, _ = workflows.load_run_design(circle)
    traj = read_sim(circle / "sim.h5")
    loop = build_loop(spec, d)
    X0, _ = state_rows(loop, traj.data)
    loop = loop.started(X0[0])
    k = len(X0) // 3
    defects = []
    for size in (0.01, 1.0):
        X = X0.copy()
        X[k, 0] += size
        rec = record(loop, [(traj.data["t"], X)])[0]
        sol = {c.name: c for c in verify_run(spec, d, rec, traj.attrs)}["closed-loop solution"]
        defects.append(sol.detail["max_defect_smooth"])
    assert defects[1] > 1e3 > defects[0]
    assert defects[1] / defects[0] == pytest.approx(100, rel=0.2)
