"""pfctl.specstore: the validated spec stored in design.h5 reads back as the same spec, and
is used only when it belongs to its text and to this code (else the text is validated)."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from pfctl import specstore
from pfctl.io import hdf5
from pfctl.io.yamlspec import load_spec

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted(p.name for p in (ROOT / "configs").glob("*.yaml")
                 if not p.name.startswith("sweep"))


@pytest.mark.parametrize("name", CONFIGS)
def test_round_trip_is_the_validated_spec(name):
    sp, text = load_spec(ROOT / "configs" / name)
    back = specstore.loads(specstore.dumps(sp, text), text)
    assert back == sp and repr(back) == repr(sp)
    assert back.model_dump() == sp.model_dump()
    assert back.model_dump(exclude_unset=True) == sp.model_dump(exclude_unset=True)
    assert type(back.path) is type(sp.path)


@pytest.mark.parametrize("name", CONFIGS)
def test_plain_records_hold_the_same_values(name):
    """``loads(..., plain=True)``: the same fields and values as the pydantic models (what
    ``pfctl simulate`` reads), without pydantic; model_copy and model_dump as pydantic's."""
    sp, text = load_spec(ROOT / "configs" / name)
    stored = specstore.dumps(sp, text)
    rec = specstore.loads(stored, text, plain=True)
    assert isinstance(rec, specstore.Record) and type(rec).__name__ == "Spec"
    assert rec.model_dump() == sp.model_dump()
    assert rec.model_dump(mode="json") == sp.model_dump(mode="json")
    assert rec.model_dump(exclude_unset=True) == sp.model_dump(exclude_unset=True)
    assert json.loads(rec.path.model_dump_json()) == json.loads(sp.path.model_dump_json())
    assert type(rec.path).__name__ == type(sp.path).__name__
    assert rec == specstore.loads(stored, text, plain=True) and rec != sp
    assert hash(rec) == hash(specstore.loads(stored, text, plain=True))
    upd = {"uncertainty": (), "tau_max": None}
    assert (rec.vessel.model_copy(update=upd).model_dump()
            == sp.vessel.model_copy(update=upd).model_dump())
    assert (rec.vessel.model_copy(update=upd).model_fields_set
            == sp.vessel.model_copy(update=upd).model_fields_set)
    with pytest.raises(TypeError):
        rec.path.type = "straight"
    with pytest.raises(AttributeError):
        rec.path.no_such_field  # noqa: B018
    reserved = set(dir(specstore.Record))
    assert not any(set(c.model_fields) & reserved for c in specstore.models().values())


def test_plain_read_builds_the_same_model(tmp_path):
    """The model built from the records is the model built from the validated spec."""
    from pfctl.build import build, check_model

    sp, text = load_spec(ROOT / "configs" / "uncertain_inertia.yaml")
    rec = specstore.loads(specstore.dumps(sp, text), text, plain=True)
    check_model(rec)
    a, b = build(sp), build(rec)
    np.testing.assert_array_equal(a.vessel.M, b.vessel.M)
    np.testing.assert_array_equal(a.vessel.tau_max, b.vessel.tau_max)
    assert a.path.length == b.path.length and a.guidance == b.guidance


def test_stale_or_damaged_forms_are_refused(monkeypatch):
    sp, text = load_spec(ROOT / "configs" / "paper_circle.yaml")
    s = specstore.dumps(sp, text)
    for stored, other in ((s, text + "\n# edited"), (s[:-5], text), (None, text),
                          (s[len(specstore.PREFIX):], text),
                          (s.replace('"m":"CirclePath"', '"m":"os.system"'), text),
                          (s.replace('"radius"', '"radios"'), text)):
        with pytest.raises(specstore.StaleSpec):
            specstore.loads(stored, other)
    for stored, other in ((s, text + "\n# edited"), (s[:-5], text), (None, text),
                          (s[len(specstore.PREFIX):], text),
                          (s.replace('"m":"CirclePath"', '"m":"os.system"'), text),
                          (s.replace('"m":"Spec"', '"m":"Specs"'), text)):
        with pytest.raises(specstore.StaleSpec):
            specstore.loads(stored, other, plain=True)
    monkeypatch.setattr(specstore, "_FINGERPRINT", ["other code"])
    with pytest.raises(specstore.StaleSpec, match="version"):
        specstore.loads(s, text)
    monkeypatch.setattr(specstore, "_FINGERPRINT", [None])  # sources unreadable
    with pytest.raises(specstore.StaleSpec):
        specstore.loads(s, text)
    with pytest.raises(TypeError):
        specstore.dumps(sp, text)


def _design(tmp_path):
    from pfctl.workflows import run_design

    run = tmp_path / "run"
    run_design(ROOT / "configs" / "paper_circle.yaml", run)
    return run


@pytest.mark.slow
def test_run_directory_reads_the_stored_spec_or_validates(tmp_path, monkeypatch):
    from pfctl import workflows

    run = _design(tmp_path)
    d, text, stored = hdf5.read_design_spec(run / "design.h5")
    assert stored is not None and "spec_validated" not in d.attrs
    spec, _, _ = workflows.load_run_design(run)
    assert spec == load_spec(ROOT / "configs" / "paper_circle.yaml")[0]
    calls = []
    real = workflows.parse_spec_text
    monkeypatch.setattr(workflows, "parse_spec_text",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    workflows.load_run_design(run)
    assert calls == []  # read back, not validated again
    # a stored form that does not match its sha256 (resealed): ignored, the text validated
    with h5py.File(run / "design.h5", "r+") as f:
        g = f["design"]
        g.attrs["spec_validated"] = g.attrs["spec_validated"].replace("300.0", "350.0")
    hdf5.seal_file(run / "design.h5")
    assert hdf5.read_design_spec(run / "design.h5")[2] is None
    spec2, _, _ = workflows.load_run_design(run)
    assert calls == [1] and spec2.path.radius == 300.0
    # a design.h5 of before the stored form: the text validated, as before
    with h5py.File(run / "design.h5", "r+") as f:
        for k in hdf5.STORED_SPEC_ATTRS:
            del f["design"].attrs[k]
    hdf5.seal_file(run / "design.h5")
    spec3, d3, _ = workflows.load_run_design(run)
    assert spec3 == spec and calls == [1, 1]
    np.testing.assert_array_equal(d3.P, d.P)


def test_fingerprint_covers_every_module(tmp_path):
    """Validation reaches into vessel.py (thrust capacity) and the path and guidance code
    (pfctl.build.check_model): a change to any module of pfctl makes a stored spec
    stale, not only a change to the spec modules."""
    import shutil

    root = Path(specstore.__file__).resolve().parent
    copy = tmp_path / "pfctl"
    shutil.copytree(root, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = specstore.fingerprint_of(copy)
    assert before == specstore.fingerprint()
    (copy / "vessel.py").write_text((copy / "vessel.py").read_text() + "\n# edited\n")
    assert specstore.fingerprint_of(copy) != before


def _reseal_stored(run, edit):
    """Edit the stored validated form of a run's design.h5 and make it self-consistent
    (its own sha256 and the file's seal): a crafted file, not a damaged one."""
    from pfctl.io.hdf5 import sha256_text

    with h5py.File(run / "design.h5", "r+") as f:
        g = f["design"]
        new = edit(g.attrs["spec_validated"])
        g.attrs["spec_validated"] = new
        g.attrs["spec_validated_sha256"] = sha256_text(new)
    hdf5.seal_file(run / "design.h5")


@pytest.mark.slow
def test_verify_validates_the_text_not_the_stored_form(tmp_path):
    """A stored form that disagrees with its text yet is self-consistent is used by
    simulate (a cache, as trusted as the file's other datasets), never by verify, which
    validates the embedded text: the run simulated from the crafted start then fails
    verify. A stored form of the wrong type falls back to the text (no traceback)."""
    from pfctl import workflows

    run = _design(tmp_path)
    _reseal_stored(run, lambda s: s.replace('"x":-650.0', '"x":-450.0', 1))
    assert workflows.load_run_design(run)[0].simulation.initial.x == -450.0
    assert workflows.load_run_design(run, validate=True)[0].simulation.initial.x == -650.0
    workflows.run_simulation(run, plot=False)
    checks, report = workflows.run_verify(run)
    assert report["overall"] == "fail"
    _reseal_stored(run, lambda s: s.replace('"x":-450.0', '"x":"oops"', 1))
    assert workflows.load_run_design(run)[0].simulation.initial.x == -650.0
