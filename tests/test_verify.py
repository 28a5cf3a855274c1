"""verify must pass good runs and fail broken ones, naming the failing check."""

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from pfctl import vessel as vessel_mod
from pfctl import workflows
from pfctl.cli import app
from pfctl.io.hdf5 import read_design
from pfctl.io.yamlspec import load_spec
from pfctl.verify import verify_run

ROOT = Path(__file__).resolve().parents[1]
RUNNER = CliRunner()


def pipeline(config, run):
    workflows.run_design(config, run)
    workflows.run_simulation(run, plot=False)
    return workflows.run_verify(run)


@pytest.fixture(scope="module")
def circle_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("circle")
    pipeline(ROOT / "configs" / "paper_circle.yaml", run)
    return run


def status_of(report, name):
    return next(c for c in report["checks"] if c["name"].startswith(name))["status"]


@pytest.mark.parametrize("config", [
    "paper_circle",  # one end-to-end pipeline stays in make test-fast
    pytest.param("straight_line", marks=pytest.mark.slow),
    pytest.param("lawnmower", marks=pytest.mark.slow),
])
@pytest.mark.slow
def test_shipped_runs_pass(config, tmp_path):
    checks, report = pipeline(ROOT / "configs" / f"{config}.yaml", tmp_path / config)
    assert report["overall"] == "pass", [(c.name, c.summary) for c in checks
                                        if c.status != "pass"]
    assert [c.name for c in checks][4:7] == ["design vs spec", "sampled-data certificate",
                                             "recorded signals"]
    assert len(checks) == 13 and checks[-1].name == "envelope"  # issue 14's check last
    assert checks[7].name == "run start"
    assert (tmp_path / config / "verify.json").exists()


@pytest.mark.slow
def test_literal_paper_not_certified(tmp_path):
    run = tmp_path / "literal"
    workflows.run_design(ROOT / "configs" / "paper_literal.yaml", run)
    workflows.run_simulation(run, plot=False)
    res = RUNNER.invoke(app, ["verify", str(run)])
    assert res.exit_code == 1
    _, report = workflows.run_verify(run)
    assert status_of(report, "C.1 kinematic decrease") == "fail"  # the +asin sign
    assert status_of(report, "V1 along trajectory") == "fail"
    assert status_of(report, "performance") == "fail"  # diverged


def mutate(src_run, dst, changes):
    """A design as a faulty tool would write it: altered arrays, a valid file."""
    import dataclasses

    from pfctl.io.hdf5 import write_design

    shutil.copytree(src_run, dst)
    d, text = read_design(dst / "design.h5")
    write_design(dst / "design.h5", dataclasses.replace(d, **changes(d)), text)
    (dst / "sim.h5").unlink()  # the design changed: its simulation no longer matches
    return dst


@pytest.mark.slow
def test_flipped_gains_fail_c2(circle_run, tmp_path):
    run = mutate(circle_run, tmp_path / "flip", changes=lambda d: {"W": -d.W, "K": -d.K})
    res = RUNNER.invoke(app, ["verify", str(run)])
    assert res.exit_code == 1
    assert status_of(workflows.run_verify(run)[1], "C.2") == "fail"


def test_P_not_positive_definite_fails_c2(circle_run, tmp_path):
    run = mutate(circle_run, tmp_path / "negP", changes=lambda d: {"P": -d.P})
    _, report = workflows.run_verify(run)
    chk = next(c for c in report["checks"] if c["name"].startswith("C.2"))
    assert chk["status"] == "fail" and "positive definite" in chk["summary"]


@pytest.mark.slow
def test_swapped_vertex_gains_fail_c2(circle_run, tmp_path):
    run = mutate(circle_run, tmp_path / "swap", changes=lambda d: {"W": d.W[::-1].copy()})
    _, report = workflows.run_verify(run)
    assert status_of(report, "C.2") == "fail"


def test_swapped_vertices_refused_as_mismatch(circle_run, tmp_path):
    run = mutate(circle_run, tmp_path / "swapv",
                 changes=lambda d: {"vertices": d.vertices[::-1].copy()})
    res = RUNNER.invoke(app, ["verify", str(run)])
    assert res.exit_code == 2
    assert "does not match its spec" in res.output


def test_edited_file_is_refused(circle_run, tmp_path):
    """Editing a dataset in place breaks the file's seal: bad input, exit 2."""
    run = tmp_path / "edited"
    shutil.copytree(circle_run, run)
    with h5py.File(run / "design.h5", "r+") as f:
        f["design"]["K"][...] = -f["design"]["K"][...]
    res = RUNNER.invoke(app, ["verify", str(run)])
    assert res.exit_code == 2


@pytest.mark.slow
def test_design_for_another_spec_is_refused(circle_run, tmp_path):
    other = tmp_path / "other"
    workflows.run_design(ROOT / "configs" / "straight_line.yaml", other)
    run = tmp_path / "mixed"
    shutil.copytree(circle_run, run)
    shutil.copy(other / "design.h5", run / "design.h5")  # sim.h5 is from the circle
    res = RUNNER.invoke(app, ["verify", str(run)])
    assert res.exit_code == 2
    assert "sha256 mismatch" in res.output
    assert len(res.output.strip().splitlines()) == 1


def test_non_affine_damping_fails_c2_between_vertices(circle_run):
    spec, _ = load_spec(ROOT / "configs" / "paper_circle.yaml")
    d, _ = read_design(circle_run / "design.h5")
    ves = vessel_mod.from_spec(spec.vessel)
    p0, p1 = d.p_range

    def A_bumped(theta):
        # D(p) + bump(p) E: equal to the model at the vertices, not affine between them.
        p = theta[:, 0]
        bump = 4 * (p - p0) * (p1 - p) / (p1 - p0) ** 2
        E = np.diag([-0.5, -0.5, -0.5]) @ ves.M  # removes 0.5 1/s of damping at mid-range
        return -ves.Minv @ (ves.D(p) + bump[:, None, None] * E)

    good = verify_run(spec, d)
    bad = verify_run(spec, d, A_of_theta=A_bumped)
    assert good[0].status == "pass"
    assert bad[0].name.startswith("C.2") and bad[0].status == "fail"
    worst_p = float(bad[0].where.split("=")[1])
    assert p0 < worst_p < p1  # found between the vertices, where only the grid looks


@pytest.mark.slow
def test_truth_plant_with_current_is_bounded(tmp_path):
    import yaml

    d = yaml.safe_load((ROOT / "configs" / "paper_circle.yaml").read_text())
    d["simulation"]["plant"] = {"model": "truth", "M_scale": [1.1, 1.1, 1.1],
                                "D_scale": [0.9, 0.9, 0.9],
                                "current": {"speed": 0.2, "direction_deg": 45.0}}
    cfg = tmp_path / "truth.yaml"
    cfg.write_text(yaml.safe_dump(d))
    checks, report = pipeline(cfg, tmp_path / "truth")
    chk = next(c for c in checks if c.name == "V1 along trajectory")
    assert chk.status == "bounded"
    bound = chk.detail["y1_ultimate_bound"]
    final = next(c for c in checks if c.name == "performance").detail["final_abs_y1"]
    assert final <= bound < 1000.0
    assert report["overall"] == "bounded"
    assert RUNNER.invoke(app, ["verify", str(tmp_path / "truth")]).exit_code == 1


def test_verify_json_output(circle_run):
    import json

    res = RUNNER.invoke(app, ["verify", str(circle_run), "--json"])
    assert res.exit_code == 0
    report = json.loads(res.output)
    assert report["overall"] == "pass"
    names = [c["name"] for c in report["checks"]]
    assert names[:2] == ["C.2 vertex LMI on grid", "C.3 Kz Schur LMI on grid"]


def test_derivative_check_catches_a_wrong_rate(circle_run):
    from pfctl.io.hdf5 import read_sim
    from pfctl.verify.lyapunov import check_derivative

    sim = read_sim(circle_run / "sim.h5").data
    assert check_derivative(sim, 2e-2).status == "pass"
    bad = dict(sim, V1dot=1.1 * sim["V1dot"])  # a 10 % error in the recorded rate
    assert check_derivative(bad, 2e-2).status == "fail"
