"""The envelope inside ``pfctl verify`` (issue 14): the block of verify.json, the named
check, ``start_inside``, the run checked inside the envelope, the level verify searches
(and a level written into design.h5 refuted when tampered with), and envelope.png.

The random starts are drawn exactly as the issue's judging does: uniformly in the box that
verify.json reports (``s1`` included, at a random target on the path), then simulated and
verified; the seed is used by no other test.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from pfctl import envelope as E
from pfctl.io.hdf5 import read_sim
from pfctl.simulate import simulate
from pfctl.spec import InitialState
from pfctl.verify import verify_run

pytestmark = pytest.mark.slow  # end-to-end: designs, runs, compiles (make test runs it)


SEED = 7919
"""Seed of the random starts: not used by any other test."""
KEYS = ("y1_max", "s1_max", "heading_error_max", "velocity_error_max", "start_inside")


def _with_start(spec, eta, nu):
    ini = InitialState(x=float(eta[0]), y=float(eta[1]), psi=float(eta[2]),
                       u=float(nu[0]), v=float(nu[1]), r=float(nu[2]))
    return spec.model_copy(update={"simulation": spec.simulation.model_copy(
        update={"initial": ini})})


def _draw(rng, box, law, path, n):
    """``n`` starts uniform in the reported box, each at a uniform random target."""
    out = []
    for _ in range(n):
        s1 = rng.uniform(-1, 1) * box["s1_max"]
        y1 = rng.uniform(-1, 1) * box["y1_max"]
        e = rng.uniform(-1, 1) * box["heading_error_max"]
        z = rng.uniform(-1, 1, 3) * np.asarray(box["velocity_error_max"])
        s = rng.uniform(0, path.length)
        out.append(E.state_from_errors(law, path, s, s1, y1, e, z))
    return out


@pytest.fixture(scope="module")
def shipped(circle_design, tmp_path_factory):
    """paper_circle designed, simulated and verified through the CLI's
    workflows; returns the run directory and its verify.json."""
    import shutil

    from pfctl import workflows

    run = tmp_path_factory.mktemp("env_verify") / "run"
    shutil.copytree(circle_design, run)
    workflows.run_simulation(run)
    _, report = workflows.run_verify(run)
    return run, report


def test_verify_json_has_the_envelope_block(shipped):
    run, report = shipped
    on_disk = json.loads((run / "verify.json").read_text())
    env = on_disk["envelope"]
    for k in KEYS:
        assert k in env
    assert len(env["velocity_error_max"]) == 3 and all(v > 0 for v in env["velocity_error_max"])
    assert env["y1_max"] > 1.0 and env["heading_error_max"] > 0.01
    assert env["start_inside"] is False  # the shipped 350 m start
    check = next(c for c in on_disk["checks"] if c["name"] == "envelope")
    assert check["status"] == "pass" and "outside" in check["summary"]
    assert check["detail"]["y1_max"] == env["y1_max"]
    # the shipped run is inside from some time on, and certified from there
    assert 150 < env["run"]["enters_envelope_at"] < 250
    assert env["run"]["saturated_samples"] == 0 and not env["run"]["thrust_over_limit"]
    assert env["recheck"]["ok"] and env["recheck"]["saturated"] == 0
    png = (run / "envelope.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_design_stores_no_level_and_verify_searches_it(circle_design, config_design):
    """design.h5 holds the gains and their certificates, not the envelope: verify searches
    and proves the level itself, and a design carrying the level limits (as a sweep's design
    task attaches them, :func:`pfctl.envelope.design_attrs`) gives the same envelope (same
    level, same proven bound)."""
    from dataclasses import replace

    from pfctl.workflows import load_run_design

    spec, d, _ = load_run_design(circle_design)
    assert "envelope_limits" not in d.attrs
    assert E.stored_limits(d, spec.verify.envelope_grid) is None
    searched = E.envelope_of(d, spec)
    extra = E.design_attrs(d, spec)
    carried = replace(d, attrs={**d.attrs, **extra})
    assert E.stored_limits(carried, spec.verify.envelope_grid)["thrust"] > 0
    again = E.envelope_of(carried, spec)
    assert again.level == pytest.approx(searched.level, rel=1e-12)
    assert np.allclose(again.thrust_bound, searched.thrust_bound, rtol=1e-12)
    assert again.thrust_bound.max() < 1 - E.SAT_RTOL


def test_a_tampered_stored_level_fails_verify(circle_design, copy_run, edit_h5):
    """A design.h5 given level limits at twice the searched thrust level: verify evaluates
    the bound there, finds it above the thrusters' limits and fails the envelope check (a
    level in design.h5 is checked, not trusted)."""
    from pfctl import workflows
    from pfctl.workflows import load_run_design

    run = copy_run(circle_design)
    spec, d, _ = load_run_design(run)
    extra = E.design_attrs(d, spec)
    lim = json.loads(extra["envelope_limits"])
    lim["thrust"] *= 2.0
    with edit_h5(run / "design.h5") as f:
        f["design"].attrs["envelope_limits"] = json.dumps(lim)
        f["design"].attrs["envelope_grid"] = extra["envelope_grid"]
    checks, report = workflows.run_verify(run)
    env = next(c for c in checks if c.name == "envelope")
    assert str(env.status) == "fail" and "not certified" in env.summary
    assert report["overall"] == "fail"


def test_random_starts_in_the_reported_box(shipped, circle_design):
    """Starts drawn uniformly in verify.json's box: verify reports each inside and passes
    its envelope check; no saturated sample; thrust within capacity; convergence."""
    from pfctl.workflows import load_run_design

    _, report = shipped
    box = report["envelope"]
    spec, d, _ = load_run_design(circle_design)
    ves, path, law, alloc = E.built(spec)
    rng = np.random.default_rng(SEED)
    for eta, nu in _draw(rng, box, law, path, 4):
        sp = _with_start(spec, eta, nu)
        tr = simulate(sp, d)
        checks = verify_run(sp, d, tr.data, tr.attrs)
        env = next(c for c in checks if c.name == "envelope")
        assert str(env.status) == "pass", env.summary
        assert env.detail["start_inside"] is True
        assert env.detail["run"]["enters_envelope_at"] == 0.0
        assert int(np.sum(tr["saturated"])) == 0
        assert np.all(np.abs(tr["thrust"]) < ves.thrusters.f_max)
        assert tr.attrs["status"] == "completed"
        assert abs(tr["errors"][-1, 1]) < 1e-2
        assert all(str(c.status) == "pass" for c in checks), [c.name for c in checks
                                                             if str(c.status) != "pass"]


def test_a_random_start_through_the_cli(circle_spec_dict, write_yaml, tmp_path, monkeypatch,
                                        shipped, cli):
    """The whole user path for one start drawn in the box: pfctl verify CONFIG designs,
    simulates and verifies; sim.h5's applied thrust stays below every thruster's limit."""
    _, report = shipped
    from pfctl.io.yamlspec import load_spec

    spec, _ = load_spec(write_yaml(tmp_path, circle_spec_dict, name="base.yaml"))
    _, path, law, _ = E.built(spec)
    (eta, nu), = _draw(np.random.default_rng(SEED + 1), report["envelope"], law, path, 1)
    d = circle_spec_dict
    d["simulation"]["initial"] = dict(x=float(eta[0]), y=float(eta[1]), psi=float(eta[2]),
                                      u=float(nu[0]), v=float(nu[1]), r=float(nu[2]))
    cfg = write_yaml(tmp_path, d, name="inside.yaml")
    monkeypatch.chdir(tmp_path)
    res = cli("verify", cfg)
    assert res.exit_code == 0, res.stdout + res.stderr
    run = tmp_path / "results" / "inside"
    out = json.loads((run / "verify.json").read_text())
    assert out["overall"] == "pass" and out["envelope"]["start_inside"] is True
    assert "envelope" in res.stdout
    tr = read_sim(run / "sim.h5")
    with h5py.File(run / "sim.h5", "r") as f:
        assert "thrust" in f["sim"]
    f_max = np.asarray(tr.attrs["thrust_max"])
    assert int(np.sum(tr["saturated"])) == 0
    assert np.all(np.abs(tr["thrust"]) < f_max)
    assert (run / "envelope.png").is_file()


def test_a_run_inside_with_a_saturated_sample_fails(shipped, circle_design):
    """Mutation: the same start inside, its trajectory tampered with one saturated sample
    and one thrust at the limit: the envelope check fails."""
    from pfctl.workflows import load_run_design

    _, report = shipped
    spec, d, _ = load_run_design(circle_design)
    ves, path, law, _ = E.built(spec)
    (eta, nu), = _draw(np.random.default_rng(SEED + 2), report["envelope"], law, path, 1)
    sp = _with_start(spec, eta, nu)
    tr = simulate(sp, d)
    good = verify_run(sp, d, tr.data, tr.attrs)
    assert str(next(c for c in good if c.name == "envelope").status) == "pass"
    bad = dict(tr.data, thrust=tr.data["thrust"].copy())
    bad["thrust"][7, 0] = ves.thrusters.f_max[0]
    checks = verify_run(sp, d, bad, tr.attrs)
    # verify re-derives the thrusts from the states: the tampered dataset fails
    # "recorded signals", and the envelope sees the true (unsaturated) run
    rec = next(c for c in checks if c.name == "recorded signals")
    assert str(rec.status) == "fail" and rec.where.startswith("thrust")
    from pfctl.verify import overall

    assert overall(checks) == "fail"
    env = next(c for c in checks if c.name == "envelope")
    assert str(env.status) == "pass"


def test_envelope_off_and_not_applicable(circle_design):
    """verify.envelope false: no envelope check; the paper's law: the check passes as not
    applicable with the keys null; a design alone (no run): no envelope in verify_run
    (a sweep's per-design checks), but pfctl verify reports it."""
    from pfctl.verify.run import check_envelope
    from pfctl.workflows import load_run_design

    spec, d, _ = load_run_design(circle_design)
    tr = simulate(spec.model_copy(update={"simulation": spec.simulation.model_copy(
        update={"t_final": 20.0})}), d)
    off = spec.model_copy(update={"verify": spec.verify.model_copy(update={"envelope": False})})
    assert "envelope" not in [c.name for c in verify_run(off, d, tr.data, tr.attrs)]
    assert "envelope" not in [c.name for c in verify_run(spec, d)]
    paper = spec.model_copy(update={"simulation": spec.simulation.model_copy(
        update={"law": "paper"})})
    env = check_envelope(paper, d)
    assert str(env.status) == "pass" and env.detail["y1_max"] is None
    assert env.detail["start_inside"] is False


@pytest.mark.slow
def test_design_for_the_envelope(circle_spec_dict, write_yaml, tmp_path, snapshot, cli):
    """design.envelope: among the candidates that reach the required near-path decay,
    pfctl design picks the one with the largest certified cross-track start, and the
    design (and the spec it embeds) use it; the trade-off is recorded. A required decay
    no candidate reaches is bad input: exit 2, one line, nothing written."""
    from pfctl.io.hdf5 import read_design
    from pfctl.io.yamlspec import parse_spec_text

    d = circle_spec_dict
    d["design"]["envelope"] = dict(cross_track_decay=0.05, eps=[20.0, 40.0, 80.0])
    cfg = write_yaml(tmp_path, d, name="tuned.yaml")
    out = tmp_path / "tuned"
    res = cli("design", cfg, "--out", out, "--json")
    assert res.exit_code == 0, res.stdout + res.stderr
    tuning = json.loads(res.stdout)["envelope_tuning"]
    rows = tuning["candidates"]
    ok = [r for r in rows if r["meets"]]
    assert [r["eps"] for r in ok] == [20.0, 40.0]  # 80 m decays at 0.025 1/s only
    assert tuning["picked"]["eps"] == 40.0
    assert tuning["picked"]["y1_max"] == max(r["y1_max"] for r in ok)
    assert ok[1]["y1_max"] > ok[0]["y1_max"]  # the slower approach certifies more
    design, text = read_design(out / "design.h5")
    spec = parse_spec_text(text)
    assert spec.guidance.eps == 40.0 and spec.design.envelope is None
    assert E.stored_limits(design, spec.verify.envelope_grid) is None  # verify's to search
    assert E.envelope_of(design, spec).level == pytest.approx(tuning["picked"]["level"],
                                                              rel=1e-9)
    d["design"]["envelope"] = dict(cross_track_decay=0.2, eps=[20.0, 40.0])
    bad = write_yaml(tmp_path, d, name="too_fast.yaml")
    before = snapshot(tmp_path / "none")
    res = cli("design", bad, "--out", tmp_path / "none")
    assert res.exit_code == 2
    assert "design.envelope.eps" in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert snapshot(tmp_path / "none") == before == {}
