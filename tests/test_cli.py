"""The command line: one stderr line and exit 2 for every bad input, nothing written."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import h5py
import pytest
import typer

from pfctl import __version__, workflows
from pfctl.cli import app
from pfctl.io import hdf5
from pfctl.io.yamlspec import load_spec

from conftest import CIRCLE

CIRCLE_TEXT = CIRCLE.read_text()
# The circle's vessel section (model and thruster lag) and the line of its radius.
VESSEL_BLOCK = CIRCLE_TEXT[CIRCLE_TEXT.index("vessel:\n"):CIRCLE_TEXT.index("path:\n")]
RADIUS_LINE = CIRCLE_TEXT[:CIRCLE_TEXT.index("  radius: 300.0")].count("\n") + 1


def sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def assert_bad_input(res, *fragments, name=None):
    """Exit 2, exactly one line on stderr (``pfctl: error: ...``), no traceback, no stdout;
    the line names ``name`` (a file) and contains every fragment."""
    err = res.stderr
    assert res.exit_code == 2, (res.exit_code, res.stdout, err, res.exception)
    lines = err.splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("pfctl: error: "), line
    assert "Traceback" not in err and "Traceback" not in res.stdout
    assert res.stdout == ""
    if name is not None:
        assert str(name) in line, line
    for frag in fragments:
        assert frag in line, line
    return line


# =========================================================================== bad specs
def _replace(old, new):
    def make(tmp):
        assert old in CIRCLE_TEXT, old
        return CIRCLE_TEXT.replace(old, new, 1)
    return make


def _custom(**change):
    def make(tmp):
        from test_spec import custom_vessel

        v = custom_vessel()
        v.update(change)
        from conftest import dump_yaml

        text = CIRCLE_TEXT.replace(VESSEL_BLOCK, "")
        return dump_yaml({"vessel": v}) + text
    return make


BAD_SPECS = {
    "malformed": (lambda t: "vessel: [\n  model: supply\n",
                  ["malformed YAML: line 3, column 1"]),
    "malformed_indent": (_replace("  K2: 0.03", " K2: 0.03"), ["malformed YAML: line"]),
    "empty": (lambda t: "", ["the spec is empty; expected a mapping"]),
    "comment_only": (lambda t: "# nothing\n", ["the spec is empty"]),
    "scalar": (lambda t: "3.5\n", ["got a single value (float 3.5); expected a mapping"]),
    "list": (lambda t: "- vessel\n- path\n", ["got a list; expected a mapping at the top level"]),
    "list_for_mapping": (_replace("guidance:\n  K1: 0.1", "guidance:\n  - K1: 0.1"),
                         ["malformed YAML"]),
    "scalar_for_mapping": (_replace(VESSEL_BLOCK, "vessel: supply\n"),
                           ["vessel: got 'supply'", "dictionary"]),
    "unknown_top": (lambda t: CIRCLE_TEXT + "extras: 1\n", ["extras: unknown key (value 1)"]),
    "unknown_nested": (_replace("  radius: 300.0", "  radius: 300.0\n  radious: 30"),
                       ["path.radious: unknown key (value 30)"]),
    "missing_key": (_replace("  K1: 0.1\n", ""), ["guidance.K1: missing required key"]),
    "missing_section": (lambda t: CIRCLE_TEXT.split("\ndesign:")[0] + "\n",
                        ["design: missing required key"]),
    "string_for_number": (_replace("radius: 300.0", "radius: '300.0'"),
                          ["path.radius: got '300.0'; expected: Input should be a valid number"]),
    "word_for_number": (_replace("K2: 0.03", "K2: fast"), ["guidance.K2: got 'fast'"]),
    "nan": (_replace("eps: 20.0", "eps: .nan"),
            ["guidance.eps: got nan; expected: Input should be a finite number"]),
    "inf": (_replace("radius: 300.0", "radius: .inf"), ["path.radius: got inf", "finite"]),
    "neg_inf_in_list": (_replace("center: [0.0, 0.0]", "center: [0.0, -.inf]"),
                        ["path.center[1]: got -inf"]),
    "nan_deg": (_replace("psi_deg: 0.0", "psi_deg: .nan"),
                ["simulation.initial.psi_deg: got nan; expected a finite number of degrees"]),
    "theta_a_zero": (_replace("theta_a: 1.0", "theta_a: 0"),
                     ["guidance.theta_a: got 0; expected a value in (0, 1] (greater than 0)"]),
    "theta_a_above_one": (_replace("theta_a: 1.0", "theta_a: 1.01"),
                          ["guidance.theta_a: got 1.01", "less than or equal to 1"]),
    "eps_zero": (_replace("eps: 20.0", "eps: 0.0"), ["guidance.eps: got 0.0", "in [0.1, 100000]"]),
    "eps_negative": (_replace("eps: 20.0", "eps: -20.0"), ["guidance.eps: got -20.0"]),
    "p_min_ge_p_max": (_replace("{min: 0.5, max: 2.8}", "{min: 2.8, max: 2.8}"),
                       ["design.parameter: min must be < max, got min=2.8, max=2.8"]),
    "p_min_gt_p_max": (_replace("{min: 0.5, max: 2.8}", "{min: 3.0, max: 0.5}"),
                       ["design.parameter: min must be < max"]),
    "u_d_outside": (_replace("u_d: 2.0", "u_d: 3.0"),
                    ["guidance.u_d = 3.0 must lie in design.parameter [0.5, 2.8]"]),
    "duplicate_key": (_replace("  radius: 300.0", "  radius: 300.0\n  radius: 250.0"),
                      [f"path.radius: duplicate key (lines {RADIUS_LINE} and "
                       f"{RADIUS_LINE + 1})"]),
    "duplicate_section": (lambda t: CIRCLE_TEXT + "verify:\n  seed: 1\n",
                          ["verify: duplicate key"]),
    "bad_path_type": (_replace("type: circle", "type: spiral"),
                      ["path.type: got 'spiral'; expected one of"]),
    "waypoint_fillet_too_large": (_replace("""  type: circle
  center: [0.0, 0.0]
  radius: 300.0
  direction: cw""", """  type: waypoints
  points: [[0, 0], [100, 0], [100, 100]]
  turn_radius: 500"""), ["path: turn_radius too large: fillets do not fit leg 0"]),
    "custom_M_not_symmetric": (_custom(M=[[5.0e6, 1.0e5, 0.0], [0.0, 8.0e6, 0.0],
                                          [0.0, 0.0, 3.0e9]]),
                               ["vessel: M must be symmetric"]),
    "custom_M_not_pd": (_custom(M=[[5.0e6, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 3.0e9]]),
                        ["vessel: M must be positive definite"]),
    "custom_B_u_singular": (_custom(B_u=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]]),
                            ["vessel: B_u must be invertible (rank 3)"]),
    "custom_missing_D0": (lambda t: _custom()(t).replace("  D0:", "  D0_not:"),
                          ["vessel.D0_not: unknown key"]),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(BAD_SPECS))
def test_bad_spec_one_line_exit_2_nothing_written(case, tmp_path, cli):
    make, fragments = BAD_SPECS[case]
    cfg = tmp_path / f"{case}.yaml"
    cfg.write_text(make(tmp_path), encoding="utf-8")
    out = tmp_path / "out"
    res = cli("design", cfg, "--out", out)
    assert_bad_input(res, f"pfctl: error: {cfg}: ", *fragments)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [cfg.name]


@pytest.mark.parametrize("content, fragment", [
    (bytes(range(256)) * 4, "binary data; expected a YAML text file"),
    (b"\xff\xfe\x00v\x00e\x00s", "binary data"),
    ("guidance: ünïcode\n".encode("latin-1"), "not UTF-8 text; expected a YAML text file"),
])
def test_binary_garbage(tmp_path, cli, content, fragment):
    cfg = tmp_path / "garbage.yaml"
    cfg.write_bytes(content)
    res = cli("design", cfg, "--out", tmp_path / "out")
    assert_bad_input(res, f"{cfg}: {fragment}")
    assert not (tmp_path / "out").exists()


def test_directory_and_missing_config(tmp_path, cli):
    (tmp_path / "dir.yaml").mkdir()
    res = cli("design", tmp_path / "dir.yaml", "--out", tmp_path / "out")
    assert_bad_input(res, f"{tmp_path / 'dir.yaml'}: is a directory; expected a YAML spec file")
    res = cli("design", tmp_path / "none.yaml", "--out", tmp_path / "out")
    assert_bad_input(res, f"{tmp_path / 'none.yaml'}: no such file")
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_bad_spec_leaves_previous_results_unchanged(circle_design, copy_run, cli, snapshot,
                                                    tmp_path):
    run = copy_run(circle_design)
    before = snapshot(run)
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(CIRCLE_TEXT.replace("theta_a: 1.0", "theta_a: 2.0"))
    res = cli("design", cfg, "--out", run)
    assert_bad_input(res, "guidance.theta_a: got 2.0", name=cfg)
    assert snapshot(run) == before and "design.h5" in before


EPS_RANGE = ("expected a value in [0.1, 100000] (greater than or equal to 0.1; the "
             "approach-angle scale is a length between 0.1 m and the frame)")
"""The refusal of guidance.eps outside its range (value, range, why)."""


@pytest.mark.slow
def test_real_process_bad_input(tmp_path, pfctl_exe):
    """The console script itself: stderr one line, exit 2, stdout empty."""
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(CIRCLE_TEXT.replace("eps: 20.0", "eps: -1"))
    p = subprocess.run([str(pfctl_exe), "design", str(cfg), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert p.returncode == 2
    assert p.stdout == ""
    assert p.stderr == f"pfctl: error: {cfg}: guidance.eps: got -1; {EPS_RANGE}\n"
    assert not (tmp_path / "o").exists()


def test_debug_shows_traceback(tmp_path, cli):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(CIRCLE_TEXT.replace("eps: 20.0", "eps: 0"))
    res = cli("--debug", "design", cfg, "--out", tmp_path / "out")
    assert res.exit_code == 2
    assert "Traceback (most recent call last)" in res.stderr
    assert "SpecError" in res.stderr
    assert res.stderr.rstrip().splitlines()[-1] == (
        f"pfctl: error: {cfg}: guidance.eps: got 0; {EPS_RANGE}")
    res = cli("design", cfg, "--out", tmp_path / "out")
    assert "Traceback" not in res.stderr  # --debug does not stick to the next invocation


# =========================================================================== outputs
def test_out_below_a_regular_file(tmp_path, cli):
    (tmp_path / "afile").write_text("keep")
    res = cli("design", CIRCLE, "--out", tmp_path / "afile" / "run")
    assert_bad_input(res, f"{tmp_path / 'afile' / 'run'}: {tmp_path / 'afile'} is not a directory")
    res = cli("design", CIRCLE, "--out", tmp_path / "afile")
    assert_bad_input(res, "is not a directory", name=tmp_path / "afile")
    assert (tmp_path / "afile").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.slow
def test_verify_output_is_a_directory(circle_design, copy_run, cli, snapshot):
    """Regression: an output that cannot be replaced was an internal error (exit 3)."""
    run = copy_run(circle_design)
    (run / "verify.json").mkdir()
    before = snapshot(run)
    res = cli("verify", run)
    assert_bad_input(res, f"{run / 'verify.json'}: cannot write here (Is a directory)")
    assert snapshot(run) == before


# =========================================================================== HDF5 inputs
@pytest.fixture(scope="module")
def sim_run(circle_design, tmp_path_factory) -> Path:
    """circle_design plus a sim.h5 (no plots); read-only."""
    run = tmp_path_factory.mktemp("sim_run") / "run"
    shutil.copytree(circle_design, run)
    workflows.run_simulation(run, plot=False)
    assert (run / "sim.h5").is_file()
    return run


def _truncate(p):
    raw = p.read_bytes()
    p.write_bytes(raw[: len(raw) // 2])


def _flip(p):
    raw = bytearray(p.read_bytes())
    for off in range(700, len(raw), 997):
        raw[off] ^= 0x5A
    p.write_bytes(bytes(raw))


def _foreign(p):
    p.unlink()
    with h5py.File(p, "w") as f:
        f.create_group("results").create_dataset("x", data=[1.0, 2.0])


def _text(p):
    p.write_text("this is not HDF5\n")


def _gone(p):
    p.unlink()


def _dir(p):
    p.unlink()
    p.mkdir()


def _alter_spec(p):
    with h5py.File(p, "r+") as f:
        g = f["design"]
        g.attrs["spec_yaml"] = g.attrs["spec_yaml"].replace("radius: 300.0", "radius: 350.0")


def _alter_spec_resealed(p):
    _alter_spec(p)
    hdf5.seal_file(p)


DESIGN_DAMAGE = {
    "missing": (_gone, "design.h5: no such file (expected a design written by pfctl)"),
    "truncated": (_truncate, "design.h5: truncated, corrupted or altered design (checksum"),
    "flipped": (_flip, "design.h5: truncated, corrupted or altered design (checksum"),
    "foreign": (_foreign, "design.h5: no /design group; not a pfctl design"),
    "text": (_text, "design.h5: unreadable or truncated HDF5 file (Unable to synchronously open"),
    "directory": (_dir, "design.h5: is a directory; expected a design file"),
    "spec_altered": (_alter_spec, "design.h5: truncated, corrupted or altered design"),
    "spec_altered_resealed": (_alter_spec_resealed, "design.h5: the embedded spec does not "
                                                    "match its sha256; the file was altered"),
}


@pytest.mark.parametrize("command", ["verify", "simulate"])
@pytest.mark.parametrize("case", sorted(DESIGN_DAMAGE))
def test_damaged_design(case, command, circle_design, copy_run, cli, snapshot):
    damage, fragment = DESIGN_DAMAGE[case]
    run = copy_run(circle_design)
    damage(run / "design.h5")
    before = snapshot(run)
    args = [command, run] + (["--no-plot"] if command == "simulate" else [])
    res = cli(*args)
    assert_bad_input(res, f"pfctl: error: {run / fragment}")
    assert snapshot(run) == before  # no verify.json, sim.h5 or plots


def test_verify_missing_run_dir(tmp_path, cli):
    res = cli("verify", tmp_path / "nothing")
    assert_bad_input(res, f"{tmp_path / 'nothing'}: not a run directory")
    assert not (tmp_path / "nothing").exists()


def _other_design(run):
    """Rewrite design.h5 as a different (still valid) design of the same spec."""
    d, text = hdf5.read_design(run / "design.h5")
    d.attrs["solve_time"] = d.attrs["solve_time"] + 1.0
    hdf5.write_design(run / "design.h5", d, text)


def _truncate_sim(run):
    _truncate(run / "sim.h5")


def _foreign_sim(run):
    (run / "sim.h5").unlink()
    with h5py.File(run / "sim.h5", "w") as f:
        f.create_group("sim").attrs["format"] = "pfctl-sim/0"


SIM_DAMAGE = {
    "other_design": (_other_design, "sim.h5: made from another design than design.h5 "
                                    "(design sha256 mismatch)"),
    "truncated": (_truncate_sim, "sim.h5: truncated, corrupted or altered simulation (sim.h5)"),
    "foreign": (_foreign_sim, "sim.h5: format 'pfctl-sim/0'; expected 'pfctl-sim/1'"),
}


@pytest.mark.parametrize("case", sorted(SIM_DAMAGE))
def test_damaged_sim(case, sim_run, copy_run, cli, snapshot):
    damage, fragment = SIM_DAMAGE[case]
    run = copy_run(sim_run)
    assert sorted(p.name for p in run.iterdir()) == ["design.h5", "sim.h5"]
    damage(run)
    before = snapshot(run)
    res = cli("verify", run)
    assert_bad_input(res, f"pfctl: error: {run / fragment}")
    assert snapshot(run) == before


@pytest.mark.slow
def test_verify_good_run_json(sim_run, copy_run, cli):
    run = copy_run(sim_run)
    res = cli("verify", run, "--json")
    assert res.exit_code == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["overall"] == "pass" and report["run"] == str(run)
    assert len(report["checks"]) >= 3 and all(c["status"] == "pass" for c in report["checks"])
    assert json.loads((run / "verify.json").read_text()) == report


# =========================================================================== help, init
def test_version(cli):
    res = cli("--version")
    assert res.exit_code == 0 and res.stdout == f"pfctl {__version__}\n"


def test_help_has_examples(cli):
    res = cli("--help")
    assert res.exit_code == 0 and "Example" in res.stdout
    names = sorted(typer.main.get_command(app).commands)
    assert {"design", "simulate", "verify", "init"} <= set(names)
    for name in names:
        res = cli(name, "--help")
        assert res.exit_code == 0, name
        assert "Example" in res.stdout, name
        assert f"pfctl {name}" in res.stdout.split("Example", 1)[1], name


def test_init_writes_a_valid_spec_and_refuses_to_overwrite(tmp_path, cli):
    target = tmp_path / "study.yaml"
    res = cli("init", target)
    assert res.exit_code == 0 and res.stdout == f"wrote {target}\n"
    spec, text = load_spec(target)
    assert spec.path.type == "circle" and "Units: SI and radians" in text
    target.write_text("# my edits\n")
    res = cli("init", target)
    assert_bad_input(res, f"{target}: exists; use --force to overwrite")
    assert target.read_text() == "# my edits\n"
    res = cli("init", target, "--force")
    assert res.exit_code == 0
    assert target.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.yaml"]


def test_init_default_name_and_directory(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = cli("init")
    assert res.exit_code == 0 and (tmp_path / "pfctl.yaml").is_file()
    (tmp_path / "d.yaml").mkdir()
    res = cli("init", tmp_path / "d.yaml", "--force")
    assert_bad_input(res, f"{tmp_path / 'd.yaml'}: is a directory")


# =========================================================================== real design
@pytest.mark.slow
def test_design_into_tmp(tmp_path, cli):
    out = tmp_path / "run"
    res = cli("design", CIRCLE, "--out", out)
    assert res.exit_code == 0, res.stderr
    assert res.stderr == ""
    assert res.stdout.startswith("design: certified (rechecked in SI)\n")
    assert f"file         {out / 'design.h5'}" in res.stdout
    assert sorted(p.name for p in out.iterdir()) == ["design.h5"]
    d, text = hdf5.read_design(out / "design.h5")
    assert text == CIRCLE_TEXT and d.attrs["alpha"] > 0


@pytest.mark.slow
def test_design_json(tmp_path, cli):
    out = tmp_path / "run"
    res = cli("design", CIRCLE, "--out", out, "--json")
    assert res.exit_code == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["file"] == str(out / "design.h5")
    assert summary["objective"] == "max_decay" and summary["status"] == "feasible"
    assert summary["alpha"] > 0 and summary["kz_mode"] == "zero"
    assert summary["vertices"] == [[0.5], [2.8]]
    d, _ = hdf5.read_design(out / "design.h5")
    assert summary["alpha"] == d.attrs["alpha"]


# =========================================================================== kill test
def _start_design(pfctl_exe, out, cwd):
    env = dict(os.environ, MPLBACKEND="Agg")
    # A shell that starts the suite in the background leaves SIGINT ignored, and a child
    # inherits that (Python then installs no KeyboardInterrupt handler): restore it.
    return subprocess.Popen([str(pfctl_exe), "design", str(CIRCLE), "--out", str(out)],
                            cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.mark.slow  # kill test: real processes, ~5 s per signal
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_killed_design_keeps_previous_design(sig, circle_design, tmp_path, pfctl_exe):
    """Kill ``pfctl design`` part-way (import, solve, write): the old design.h5 stays intact
    (same sha256, readable) and nothing replaces it. SIGKILL can leave an orphaned
    ``.design.h5.*.tmp`` (nothing runs after SIGKILL); SIGINT cleans it up."""
    killed = 0
    replaced_after_rename = []
    for delay in (0.05, 0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.2):  # design: ~0.6 s idle
        out = tmp_path / f"run_{delay}"
        shutil.copytree(circle_design, out)
        old = sha(out / "design.h5")
        proc = _start_design(pfctl_exe, out, tmp_path)
        time.sleep(delay)
        finished = proc.poll() is not None
        if not finished:
            proc.send_signal(sig)
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
        names = sorted(p.name for p in out.iterdir())
        assert "design.h5" in names
        _, text = hdf5.read_design(out / "design.h5")  # readable, whatever happened
        assert text == CIRCLE_TEXT
        others = [n for n in names if n != "design.h5"]
        if finished or proc.returncode == 0:  # it completed before the signal landed
            assert proc.returncode == 0, err
            assert others == []
            continue
        if sha(out / "design.h5") != old:
            # the signal landed after the atomic rename: the new file is complete and sealed
            assert hdf5.check_seal(out / "design.h5", "design") is True
            assert others == [], names
            replaced_after_rename.append(delay)
            continue
        killed += 1
        if sig == signal.SIGKILL:
            assert all(n.startswith(".design.h5.") and n.endswith(".tmp") for n in others), names
        else:
            assert others == [], names
            assert proc.returncode != 0
    assert killed >= 3, f"only {killed} runs were killed part-way; the test proved little"


@pytest.mark.slow  # end to end: design, three simulations, four verifications
# =========================================================================== verify CONFIG
def test_verify_config_designs_simulates_then_reuses(tmp_path, cli, monkeypatch):
    """``pfctl verify CONFIG`` works like ``pfctl simulate CONFIG``: it designs and
    simulates into results/<stem>/ when needed, reuses a matching run, and redoes the
    simulation when sim.h5 belongs to another design."""
    monkeypatch.chdir(tmp_path)
    config = tmp_path / "circle.yaml"
    config.write_text(CIRCLE_TEXT)
    run = Path("results") / "circle"
    res = cli("verify", config)
    assert res.exit_code == 0, res.stderr
    assert res.stdout.rstrip().endswith(f"overall: pass  (wrote {run}/verify.json)")
    # verify draws the certified envelope with the run (envelope.png), no other plot
    assert sorted(p.name for p in run.iterdir()) == ["design.h5", "envelope.png", "sim.h5",
                                                     "verify.json"]
    first = {n: sha(run / n) for n in ("design.h5", "sim.h5")}
    report = json.loads((run / "verify.json").read_text())
    assert report["overall"] == "pass"
    assert {"V1 along trajectory", "performance"} <= {c["name"] for c in report["checks"]}

    res = cli("verify", config)  # the run matches its config: nothing is redone
    assert res.exit_code == 0, res.stderr
    assert {n: sha(run / n) for n in first} == first

    # same spec, another design file (as after pfctl design --out): sim.h5 no longer
    # belongs to design.h5, so verify CONFIG simulates again instead of refusing
    d, text = hdf5.read_design(run / "design.h5")
    d.attrs["solve_time"] += 1.0
    hdf5.write_design(run / "design.h5", d, text)
    res = cli("verify", config)
    assert res.exit_code == 0, res.stderr
    assert sha(run / "sim.h5") != first["sim.h5"]
    attrs = hdf5.read_sim(run / "sim.h5").attrs
    assert attrs["design_sha256"] == hdf5.sha256_file(run / "design.h5")

    res = cli("verify", run)  # and the run directory itself verifies as before
    assert res.exit_code == 0, res.stderr


def test_verify_bad_config_is_bad_input(tmp_path, cli, monkeypatch, write_text):
    monkeypatch.chdir(tmp_path)
    bad = write_text(tmp_path, CIRCLE_TEXT.replace("radius: 300.0", "radius: -300.0"), "bad.yaml")
    res = cli("verify", bad)
    assert_bad_input(res, "path.radius")
    assert not Path("results").exists()
    res = cli("verify", tmp_path / "missing.yaml")
    assert_bad_input(res, "missing.yaml: no such file")
