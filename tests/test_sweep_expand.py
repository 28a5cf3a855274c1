"""Study files and their expansion (pfctl.sweep.study, keys, expand)."""

from __future__ import annotations

import numpy as np
import pytest
from sweep_helpers import SMALL_MC, study_file

from pfctl import sweep
from pfctl.errors import SpecError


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
    # one design per controller (the lag and sampled-data certificates are of the law
    # simulated); the plant and the start do not change the design
    assert len({s.design for s in scs}) == 2
    assert len({s.design for s in scs if s.values["simulation.controller"] == "kaminer"}) == 1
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


def test_expand_refuses_two_keys_for_one_field(tmp_path):
    p = study_file(tmp_path, """
base: base.yaml
grid:
  simulation.initial.psi: [0.0]
  simulation.initial.psi_deg: [10.0]
""")
    with pytest.raises(SpecError, match="simulation.initial.psi_deg: the same field as"):
        sweep.expand(sweep.load_study(p))


@pytest.mark.parametrize("body, n", [
    ("grid:\n  guidance.K2: {start: 0.01, stop: 0.1, num: 100000}\n"
     "  simulation.initial.x: {start: -700.0, stop: -500.0, num: 100000}", "1e+10"),
    ("monte_carlo: {samples: 1000000, seed: 0, parameters: {simulation.initial.y: "
     "{dist: uniform, low: -1.0, high: 1.0}}}", "1e+06"),
])
def test_too_big_a_study_is_refused_at_once_with_an_estimate(tmp_path, cli, body, n):
    """D22: refused before anything is expanded (no allocation, no file), one line with
    the number of scenarios, the time and the table size."""
    import resource

    p = study_file(tmp_path, "base: base.yaml\n" + body + "\n")
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    r = cli("sweep", p, "--out", tmp_path / "out")
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before  # [KiB]
    assert r.exit_code == 2, r.stdout + r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1
    assert f"{n} scenarios x ~30 ms" in err and "of table" in err and "limit" in err
    assert grown < 200_000, f"{grown} KiB allocated before refusing"
    assert not (tmp_path / "out").exists()
    with pytest.raises(Exception, match="scenarios x"):
        sweep.expand(sweep.load_study(p))


def test_expansion_is_lazy(tmp_path):
    p = study_file(tmp_path, "base: base.yaml\ngrid:\n"
                   "  simulation.initial.x: {start: -700.0, stop: -500.0, num: 100000}\n")
    st = sweep.load_study(p)
    it = sweep.iter_scenarios(st)
    first = [next(it) for _ in range(3)]
    assert [s.index for s in first] == [0, 1, 2]
    assert first[1].spec.simulation.initial.x == pytest.approx(-700.0 + 200.0 / 99999)


def test_starts_checked_in_blocks_as_one_at_a_time(tmp_path, monkeypatch):
    """Monte Carlo starts are checked together (build.check_starts, blocks of
    expand.START_BLOCK): the same valid and invalid scenarios, messages and hashes as the
    one-at-a-time check (build.check_start); starts on both sides of max_cross_track, a
    block boundary inside the study."""
    import importlib

    expand_mod = importlib.import_module("pfctl.sweep.expand")
    one = expand_mod._sample

    text = """
base: base.yaml
set:
  simulation.max_cross_track: 360.0
monte_carlo:
  samples: 40
  seed: 3
  parameters:
    simulation.initial.x: {dist: uniform, low: -700.0, high: -600.0}
    simulation.initial.y: {dist: uniform, low: -100.0, high: 100.0}
"""
    st = sweep.load_study(study_file(tmp_path, text))
    monkeypatch.setattr(expand_mod, "START_BLOCK", 7)
    blocks = sweep.expand(st)
    monkeypatch.setattr(expand_mod, "check_starts", lambda specs: [None] * len(specs))
    monkeypatch.setattr(expand_mod, "_sample", lambda *a, start=True: one(*a))  # full check
    ones = sweep.expand(st)
    bad = [s for s in blocks if s.invalid is not None]
    assert 5 <= len(bad) <= 35 and all("max_cross_track = 360" in s.invalid for s in bad)
    assert [(s.hash, s.invalid, s.design) for s in blocks] == \
        [(s.hash, s.invalid, s.design) for s in ones]



@pytest.mark.parametrize("name", ["sweep_small", "sweep_compare", "sweep_current",
                                  "sweep_mc"])
def test_recipe_rebuilds_every_scenario_spec_from_its_values(name):
    """What a worker gets (the study's recipe and a scenario's varied values) builds the
    expansion's spec exactly: the same model and the same scenario hash (grid axes,
    variant bundles, Monte Carlo floats)."""
    from pathlib import Path

    from pfctl.sweep.expand import recipe, scenario_hash

    root = Path(__file__).resolve().parents[1]
    st = sweep.load_study(root / "configs" / f"{name}.yaml")
    rec = recipe(st)
    scs = [sc for sc in sweep.iter_scenarios(st) if sc.spec is not None][:300]
    assert scs
    for sc in scs:
        sp = rec.spec(sc.values)
        assert sp == sc.spec and scenario_hash(sp, st.code) == sc.hash


def test_values_task_refuses_a_spec_that_is_not_the_expansions(tmp_path):
    """A scenario whose values do not rebuild its hash is an error row, not a result."""
    from pfctl.sweep import tasks
    from pfctl.sweep.expand import recipe

    st = sweep.load_study(study_file(tmp_path, SMALL_MC.format(seed=3)))
    sc = next(sc for sc in sweep.iter_scenarios(st) if sc.spec is not None)
    vals = dict(sc.values, **{"simulation.plant.D_scale[1]": 1.15})
    out = tasks.values_task(recipe(st), [vals], [sc.hash], design=None)
    assert out[0]["status"] == "error" and "not the expansion's" in out[0]["reason"]


def test_design_key_has_every_field_the_design_reads(circle_spec_dict, make_spec):
    """pfctl design reads simulation.{controller, law, sample_time, delay, allocation} and
    verify.{envelope, envelope_grid} (the lag and sampled-data certificates, the envelope's
    level search): scenarios that differ there get their own design; scenarios that differ
    only in the start, the plant or the integration share one."""
    import copy

    from pfctl.sweep.expand import design_hash

    base = make_spec(circle_spec_dict)
    h0 = design_hash(base, "code")

    def edited(section, key, value, **more):
        d = copy.deepcopy(circle_spec_dict)
        d.setdefault(section, {})[key] = value
        d[section].update(more)
        return design_hash(make_spec(d), "code")

    assert edited("simulation", "sample_time", 0.1, delay=0.05) != edited(
        "simulation", "sample_time", 0.1)
    for section, key, value in (("simulation", "sample_time", 0.1),
                                ("simulation", "law", "feedforward_current"),
                                ("simulation", "allocation", False),
                                ("verify", "envelope", False),
                                ("verify", "envelope_grid", 21)):
        assert edited(section, key, value) != h0, (section, key)
    for section, key, value in (("simulation", "t_final", 300.0),
                                ("simulation", "rtol", 1e-8),
                                ("simulation", "output_rate", 4.0)):
        assert edited(section, key, value) == h0, (section, key)
    d = copy.deepcopy(circle_spec_dict)
    d["simulation"]["initial"]["x"] = -640.0
    assert design_hash(make_spec(d), "code") == h0
