"""Shared fixtures for the pfctl tests (names are stable; other test files rely on them).

Paths and specs
    repo_root           Path of the repository (session).
    configs_dir         ``repo_root / "configs"`` (session).
    circle_config       Path of ``configs/paper_circle.yaml`` (session).
    circle_spec_text    Exact text of that file (session).
    circle_spec_dict    That file parsed by pfctl's strict YAML loader into a plain dict,
                        ``*_deg`` keys still in degrees (a fresh deep copy per test: mutate
                        freely).
    make_spec           ``make_spec(mapping, source=None) -> Spec`` via
                        ``pfctl.io.yamlspec.spec_from_mapping`` (raises SpecError).
    config_run          ``config_run(name) -> Path``: a run directory with design.h5 (the
                        cached design) and sim.h5 of ``configs/<name>.yaml`` (session-cached;
                        tests that edit files work on a copy)
    config_design       ``config_design(name) -> (Spec, Design)`` of ``configs/<name>.yaml``
                        (``name`` without suffix), solved once per session and cached:
                        treat both as read-only (specs and designs are frozen).
    write_yaml          ``write_yaml(directory, mapping, name="spec.yaml") -> Path``: dump a
                        mapping as YAML (keys in order; nan/inf as .nan/.inf) and return the
                        file.
    write_text          ``write_text(directory, text_or_bytes, name="spec.yaml") -> Path``.

Runs and files
    run_dir             ``tmp_path / "run"``, not created (a place for ``--out``).
    circle_design       Session-scoped: a real design of paper_circle.yaml (``pfctl
                        design``'s workflow), solved once per session. Returns the run
                        directory holding ``design.h5``; treat it as read-only (copy it with
                        ``copy_run``): seven modules share it.
    copy_run            ``copy_run(src_dir, name="run") -> Path``: copy a run directory into
                        this test's tmp_path.
    snapshot            ``snapshot(directory) -> {relative path: sha256}`` of every file
                        below a directory ({} if it does not exist): compare before/after to
                        show that nothing was written.
    edit_h5             Context manager ``with edit_h5(path) as f:`` opening an HDF5 file
                        with h5py in "r+" mode and re-sealing it afterwards (pfctl files
                        carry a sha256 seal in their user block; an edit without re-sealing
                        is refused as "altered", exit 2). Use it to test the checks behind
                        the seal.

CLI
    cli                 ``cli(*args) -> click Result`` through typer's CliRunner with
                        ``pfctl.cli.app`` (``result.stdout``, ``result.stderr`` and
                        ``result.exit_code`` are separate).
    pfctl_exe           Path of the installed ``pfctl`` console script (for subprocess tests).

Markers (registered in pyproject.toml; ``--strict-markers`` refuses others)
    slow                Long end-to-end runs (real processes, kills, whole studies):
                        ``make test-fast`` (``-m "not slow"``) skips them, ``make test`` runs
                        everything.
    dask                Needs ``dask.distributed``: skipped, with the reason, when it is not
                        importable (it is an optional dependency, the ``sweep`` extra).
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import math
import os
import shutil
import sys
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("MPLBACKEND", "Agg")
# BLAS single-threaded, as pfctl runs it (pfctl.entry.main; and pfctl.forkjoin forks
# only a process without other threads, OpenBLAS's pool included), if numpy is not loaded
# yet (by a plugin: then the fork tests of test_forkjoin.py skip, naming the threads)
from pfctl.commands import BLAS_THREAD_VARIABLES  # noqa: E402 - imports no numpy

for _var in BLAS_THREAD_VARIABLES:
    os.environ.setdefault(_var, "1")

REPO_ROOT = Path(__file__).resolve().parents[1]


def _importable(name: str) -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def pytest_collection_modifyitems(config, items):
    """Skip ``dask``-marked tests when dask.distributed is not installed."""
    if _importable("distributed"):
        return
    skip = pytest.mark.skip(reason="dask.distributed is not installed (pip install "
                                   "'pfctl[sweep]')")
    for item in items:
        if "dask" in item.keywords:
            item.add_marker(skip)
CIRCLE = REPO_ROOT / "configs" / "paper_circle.yaml"


_RUN_ONLY = ("plant", "t_final", "output_rate", "rtol", "atol")
"""``simulation`` keys that ``pfctl design`` does not read (the plant the run simulates, its
horizon, output rate and integrator tolerances): edits of these alone reuse a design."""

_EDITED_DESIGNS: dict = {}
"""Design-relevant spec JSON -> the Design ``pfctl design`` made for it (this session)."""


def _design_key(spec) -> str:
    import json

    d = spec.model_dump(mode="json")
    d["simulation"] = {k: v for k, v in d["simulation"].items() if k not in _RUN_ONLY}
    return json.dumps(d, sort_keys=True)


def run_edited_config(tmp_path, name: str, edit):
    """Design, simulate and verify ``configs/<name>.yaml`` after ``edit(dict)``: ``({check
    name: Check}, report, run dir)``.

    The design is ``pfctl design``'s (workflows.run_design), solved once per session for
    each design-relevant content: a spec that differs from an earlier one only in
    ``simulation.{plant, t_final, output_rate, rtol, atol}`` gets that design, written
    with its own spec text (as ``pfctl design`` would write it)."""
    import yaml

    from pfctl import workflows
    from pfctl.io import hdf5
    from pfctl.io.yamlspec import load_spec

    d = yaml.safe_load((REPO_ROOT / "configs" / f"{name}.yaml").read_text())
    edit(d)
    cfg = tmp_path / f"{name}.yaml"
    cfg.write_text(yaml.safe_dump(d))
    run = tmp_path / name
    spec, text = load_spec(cfg)
    key = _design_key(spec)
    if key in _EDITED_DESIGNS:
        run.mkdir(parents=True, exist_ok=True)
        hdf5.write_design(run / "design.h5", _EDITED_DESIGNS[key], text)
    else:
        workflows.run_design(cfg, run)
        _EDITED_DESIGNS[key] = hdf5.read_design(run / "design.h5")[0]
    workflows.run_simulation(run, plot=False)
    checks, report = workflows.run_verify(run)
    return {c.name: c for c in checks}, report, run


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def configs_dir(repo_root) -> Path:
    return repo_root / "configs"


@pytest.fixture(scope="session")
def circle_config() -> Path:
    return CIRCLE


@pytest.fixture(scope="session")
def circle_spec_text() -> str:
    return CIRCLE.read_text(encoding="utf-8")


@pytest.fixture(scope="session")
def _circle_spec_dict_master(circle_spec_text) -> dict:
    from pfctl.io.yamlspec import parse_yaml

    return parse_yaml(circle_spec_text, str(CIRCLE))


@pytest.fixture
def circle_spec_dict(_circle_spec_dict_master) -> dict:
    return copy.deepcopy(_circle_spec_dict_master)


@pytest.fixture(scope="session")
def make_spec():
    from pfctl.io.yamlspec import spec_from_mapping

    def make(mapping, source=None):
        return spec_from_mapping(mapping, source)

    return make


@pytest.fixture(scope="session")
def config_design():
    from pfctl.design.synthesis import synthesize
    from pfctl.io.yamlspec import load_spec

    cache = {}

    def get(name):
        if name not in cache:
            spec, _ = load_spec(REPO_ROOT / "configs" / f"{name}.yaml")
            cache[name] = (spec, synthesize(spec))
        return cache[name]

    return get


@pytest.fixture(scope="session")
def config_run(tmp_path_factory, config_design):
    from pfctl import workflows
    from pfctl.io import hdf5

    cache = {}

    def get(name):
        if name not in cache:
            _, d = config_design(name)
            run = tmp_path_factory.mktemp(name)
            text = (REPO_ROOT / "configs" / f"{name}.yaml").read_text(encoding="utf-8")
            hdf5.write_design(run / "design.h5", d, text)
            workflows.run_simulation(run, plot=False)
            cache[name] = run
        return cache[name]

    return get


class _SpecDumper(yaml.SafeDumper):
    """Dumps tuples as lists and floats so that pfctl's YAML 1.2 loader reads them back."""


def _represent_float(dumper, value):
    if math.isnan(value):
        text = ".nan"
    elif math.isinf(value):
        text = ".inf" if value > 0 else "-.inf"
    else:
        text = repr(float(value))
        if "." not in text and "e" not in text:
            text += ".0"
    return dumper.represent_scalar("tag:yaml.org,2002:float", text)


_SpecDumper.add_representer(float, _represent_float)
_SpecDumper.add_representer(tuple, lambda d, v: d.represent_list(list(v)))


def dump_yaml(mapping) -> str:
    return yaml.dump(mapping, Dumper=_SpecDumper, sort_keys=False, allow_unicode=True)


@pytest.fixture(scope="session")
def write_yaml():
    def write(directory, mapping, name="spec.yaml") -> Path:
        p = Path(directory) / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(dump_yaml(mapping), encoding="utf-8")
        return p

    return write


@pytest.fixture(scope="session")
def write_text():
    def write(directory, content, name="spec.yaml") -> Path:
        p = Path(directory) / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content, encoding="utf-8")
        return p

    return write


@pytest.fixture
def run_dir(tmp_path) -> Path:
    return tmp_path / "run"


@pytest.fixture(scope="session")
def circle_design(tmp_path_factory):
    from pfctl import workflows

    out = tmp_path_factory.mktemp("circle_design")
    workflows.run_design(CIRCLE, out)
    assert (out / "design.h5").is_file()
    before = _snapshot(out)
    yield out
    # shared by the whole session: a test that wrote into it would leak into the others
    assert _snapshot(out) == before, "a test wrote into the shared circle_design run"


@pytest.fixture(scope="module")
def circle(circle_design):
    """paper_circle's ``(spec, design, vessel, kinematic law, path curvatures)`` from the
    session's design (the sampled-data and thruster-lag certificates' tests)."""
    from pfctl import paths
    from pfctl import vessel as vessel_mod
    from pfctl.guidance import KinematicLaw
    from pfctl.io.hdf5 import read_design
    from pfctl.io.yamlspec import load_spec

    design, _ = read_design(circle_design / "design.h5")
    spec, _ = load_spec(CIRCLE)
    ves = vessel_mod.from_spec(spec.vessel)
    kin = KinematicLaw.from_spec(spec.guidance)
    path = paths.from_spec(spec.path)
    return spec, design, ves, kin, path.k


@pytest.fixture
def copy_run(tmp_path):
    def copy_(src, name="run") -> Path:
        dst = tmp_path / name
        shutil.copytree(src, dst)
        return dst

    return copy_


def _snapshot(directory) -> dict:
    d = Path(directory)
    if not d.exists():
        return {}
    out = {}
    for p in sorted(d.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(d))] = hashlib.sha256(p.read_bytes()).hexdigest()
        elif p.is_dir():
            out[str(p.relative_to(d)) + "/"] = "dir"
    return out


@pytest.fixture(scope="session")
def snapshot():
    return _snapshot


@pytest.fixture(scope="session")
def edit_h5():
    @contextlib.contextmanager
    def edit(path):
        import h5py

        from pfctl.io.hdf5 import seal_file

        with h5py.File(path, "r+") as f:
            yield f
        seal_file(path)

    return edit


@pytest.fixture
def cli():
    from typer.testing import CliRunner

    from pfctl.cli import app

    runner = CliRunner()

    def invoke(*args):
        return runner.invoke(app, [str(a) for a in args])

    return invoke


@pytest.fixture(scope="session")
def pfctl_exe() -> Path:
    exe = Path(sys.executable).parent / "pfctl"
    assert exe.exists(), f"no pfctl console script beside {sys.executable}"
    return exe

