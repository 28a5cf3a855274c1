"""The I/O edges: strict YAML in, atomic sealed HDF5 out, defensive readers."""

from __future__ import annotations

import math
import os
import shutil
import stat
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pfctl.errors import InputError, SpecError
from pfctl.io import hdf5
from pfctl.io.yamlspec import load_spec, parse_spec_text, parse_yaml, read_spec_text
from pfctl.spec import Spec

from conftest import CIRCLE

CIRCLE_TEXT = CIRCLE.read_text()


def one_line(exc) -> str:
    text = str(exc)
    assert text and "\n" not in text, repr(text)
    return text


# =========================================================================== YAML
@pytest.mark.parametrize("text, value", [
    ("1e-4", 1e-4), ("1.0e-4", 1e-4), ("-2E+3", -2000.0), ("1e3", 1000.0), (".5", 0.5),
    ("3.", 3.0), ("1_000", 1000), ("0.25", 0.25), (".inf", math.inf), ("-.inf", -math.inf),
    ("42", 42), ("'1e-4'", "1e-4"), ("true", True), ("cw", "cw"),
])
def test_yaml_scalars(text, value):
    got = parse_yaml(f"a: {text}")["a"]
    assert got == value and type(got) is type(value)


def test_yaml_nan():
    assert math.isnan(parse_yaml("a: .nan")["a"])


def test_1e_minus_4_in_spec(circle_spec_text):
    spec = parse_spec_text(circle_spec_text.replace("gamma: 1.0e-4", "gamma: 1e-4"))
    assert spec.guidance.gamma == 1e-4


@pytest.mark.parametrize("text, path, fragment", [
    ("a: 1\na: 2\n", "a", "duplicate key (lines 1 and 2)"),
    ("a: 1\n'a': 2\n", "a", "duplicate key"),
    ("path:\n  radius: 1\n  type: circle\n  radius: 2\n", "path.radius",
     "duplicate key (lines 2 and 4)"),  # regression: the path used to be just "radius"
    ("vessel:\n  uncertainty:\n    - {name: q, name: r}\n", "vessel.uncertainty[0].name",
     "duplicate key (line"),
    ("a: &x [*x]\n", "a[0]", "recursive alias"),  # regression: was RecursionError
    ("a: " + "[" * 60 + "]" * 60 + "\n", None, "nested deeper than 50 levels"),
    ("? [1, 2]\n: 3\n", "", "a mapping key must be a plain value"),
])
def test_yaml_structure_refused(text, path, fragment):
    with pytest.raises(SpecError) as info:
        parse_yaml(text, "s.yaml")
    msg = one_line(info.value)
    assert msg.startswith("s.yaml: ") and fragment in msg, msg
    if path is not None:
        assert info.value.path == path, msg


@pytest.mark.parametrize("text, fragment", [
    ("vessel: [\n", "malformed YAML: line 2, column 1: expected the node content"),
    ("a: b: c\n", "malformed YAML: line 1, column 5: mapping values are not allowed here"),
    ("\tx: 1\n", "malformed YAML: line 1, column 1: found character '\\t'"),
    ("a: 1\n---\nb: 2\n", "malformed YAML: line 2, column 1: but found another document"),
    ("a: *nope\n", "found undefined alias 'nope'"),
    ("a: !!python/object:os.system x\n", "could not determine a constructor"),
    ("a: \x07\n", "malformed YAML: unacceptable character #x0007"),
    ("[" * 5000, "malformed YAML: nested deeper than 50 levels"),  # regression: RecursionError
])
@pytest.mark.slow
def test_malformed_yaml(text, fragment):
    with pytest.raises(SpecError) as info:
        parse_spec_text(text, "s.yaml")
    msg = one_line(info.value)
    assert msg.startswith("s.yaml: ") and fragment in msg, msg


@pytest.mark.parametrize("text, fragment", [
    ("a: !!float x\n", "line 1: 'x' is not a YAML float"),
    ("a: 1\nb: !!bool maybe\n", "line 2: 'maybe' is not a YAML boolean"),
    ("a: !!timestamp soon\n", "line 1: 'soon' is not a date or time"),
    ("a: 2001-02-30\n", "line 1: '2001-02-30' is not a date or time (day is out of range"),
    ('a: !!float ""\n', "line 1: '' is not a YAML float"),
    ("a: !!float\n", "line 1: '' is not a YAML float"),
    ('a: !!float "_"\n', "line 1: '_' is not a YAML float"),
    ('a: [1.0, !!float "__"]\n', "line 1: '__' is not a YAML float"),
    ("a: !!timestamp 99999-01-01\n", "line 1: '99999-01-01' is not a date or time"),
    ("a: !!timestamp\n", "line 1: '' is not a date or time"),
])
def test_tagged_scalars_that_python_refuses_are_one_line(text, fragment):
    """PyYAML's constructors raise ValueError / KeyError / IndexError (``!!float ""``) on
    these (an internal error, exit 3, before): bad input, one line."""
    with pytest.raises(SpecError) as info:
        parse_yaml(text, "s.yaml")
    assert one_line(info.value).startswith(f"s.yaml: {fragment}"), str(info.value)
    assert parse_yaml("a: !!float 1\nb: !!bool yes\nc: 2001-02-28\n")["a"] == 1.0


@pytest.mark.parametrize("text", ["a: !!timestamp soon\n", "a: !!timestamp 99999-01-01\n",
                                  "a: !!timestamp\n"])
def test_timestamp_refusal_tells_no_pyyaml_internals(text):
    """A reason is given for datetime's ValueError only ('day is out of range for month'),
    never PyYAML's AttributeError ('NoneType' object has no attribute 'groupdict')."""
    with pytest.raises(SpecError) as info:
        parse_yaml(text, "s.yaml")
    msg = one_line(info.value)
    assert msg.endswith("is not a date or time"), msg
    assert "NoneType" not in msg and "groupdict" not in msg, msg


_K2_LINE = CIRCLE_TEXT[:CIRCLE_TEXT.index("  K2: 0.03")].count("\n") + 1
_SWEEP_TEXT = (Path(__file__).resolve().parents[1] / "configs" / "sweep_small.yaml").read_text()


@pytest.mark.parametrize("command, value, fragment", [
    ("design", '!!float ""', "'' is not a YAML float"),
    ("design", "!!float", "'' is not a YAML float"),
    ("design", '!!float "_"', "'_' is not a YAML float"),
    ("design", "!!timestamp soon", "'soon' is not a date or time"),
    ("design", "!!timestamp 99999-01-01", "'99999-01-01' is not a date or time"),
    ("design", "!!timestamp", "'' is not a date or time"),
    ("sweep", '[!!float "", 0.04]', "'' is not a YAML float"),
    ("sweep", "[!!float , 0.04]", "'' is not a YAML float"),
    ("sweep", '[0.02, !!float "_"]', "'_' is not a YAML float"),
    ("sweep", "[!!timestamp soon, 0.04]", "'soon' is not a date or time"),
])
def test_tagged_scalar_refusals_from_the_command_line(tmp_path, pfctl_exe, command, value,
                                                      fragment):
    """The console script (design through entry.py, sweep through typer): exit 2, one
    line naming the file, the line and the value, no traceback, nothing written."""
    if command == "design":
        text = CIRCLE_TEXT.replace("  K2: 0.03", f"  K2: {value}", 1)
        line = _K2_LINE
    else:
        assert "guidance.K2: [0.02, 0.04]" in _SWEEP_TEXT
        text = _SWEEP_TEXT.replace("guidance.K2: [0.02, 0.04]", f"guidance.K2: {value}", 1)
        text = text.replace("base: paper_circle.yaml", f"base: {CIRCLE}", 1)
        line = text[:text.index("guidance.K2:")].count("\n") + 1
    src = tmp_path / "bad.yaml"
    src.write_text(text)
    out = tmp_path / "out"
    p = subprocess.run([str(pfctl_exe), command, str(src), "--out", str(out)],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert p.stdout == "" and "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0] == f"pfctl: error: {src}: line {line}: {fragment}", lines[0]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bad.yaml"]


def test_alias_bomb_is_refused_quickly():
    lines = ["a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    for i in range(8):
        prev, cur = chr(97 + i), chr(98 + i)
        lines.append(f"{cur}: &{cur} [" + ", ".join([f"*{prev}"] * 10) + "]")
    with pytest.raises(SpecError) as info:
        parse_spec_text("\n".join(lines), "bomb.yaml")
    assert "holds more than 200000 values through aliases" in one_line(info.value)


def test_merge_keys_and_anchors_work(circle_spec_text):
    text = circle_spec_text.replace("  parameter: {min: 0.5, max: 2.8}",
                                    "  parameter: &range {min: 0.5, max: 2.8}")
    spec = parse_spec_text(text)
    assert spec.design.parameter.max == 2.8
    assert parse_yaml("b: &b {x: 1}\nd: {<<: *b, y: 2}")["d"] == {"x": 1, "y": 2}


@pytest.mark.parametrize("text", ["", "# just a comment\n", "---\n", "~\n"])
def test_empty_documents(text):
    with pytest.raises(SpecError) as info:
        parse_spec_text(text, "e.yaml")
    assert one_line(info.value) == ("e.yaml: the spec is empty; expected a mapping with vessel, "
                                    "path, guidance and design")


def test_read_spec_text_refusals(tmp_path):
    with pytest.raises(InputError, match=r"nope\.yaml: no such file$"):
        read_spec_text(tmp_path / "nope.yaml")
    (tmp_path / "d.yaml").mkdir()
    with pytest.raises(InputError, match=r"d\.yaml: is a directory; expected a YAML spec file"):
        read_spec_text(tmp_path / "d.yaml")
    (tmp_path / "b.yaml").write_bytes(b"vessel:\x00\x01\x02")
    with pytest.raises(InputError, match=r"b\.yaml: binary data; expected a YAML text file"):
        read_spec_text(tmp_path / "b.yaml")
    (tmp_path / "l.yaml").write_bytes("a: \xe9t\xe9\n".encode("latin-1"))
    with pytest.raises(InputError, match=r"l\.yaml: not UTF-8 text"):
        read_spec_text(tmp_path / "l.yaml")
    (tmp_path / "bom.yaml").write_bytes(b"\xef\xbb\xbf" + CIRCLE_TEXT.encode())
    spec, _ = load_spec(tmp_path / "bom.yaml")
    assert spec.path.radius == 300.0


def test_load_spec_returns_exact_text(circle_config):
    spec, text = load_spec(circle_config)
    assert isinstance(spec, Spec) and text == CIRCLE_TEXT


def test_source_prefix_for_spec_errors(tmp_path, write_yaml, circle_spec_dict):
    circle_spec_dict["guidance"]["eps"] = -3.0
    p = write_yaml(tmp_path, circle_spec_dict, "neg.yaml")
    with pytest.raises(SpecError) as info:
        load_spec(p)
    assert one_line(info.value) == (
        f"{p}: guidance.eps: got -3.0; expected a value in [0.1, 100000] (greater than or "
        "equal to 0.1; the approach-angle scale is a length between 0.1 m and the frame)")
    assert info.value.path == "guidance.eps" and info.value.source == str(p)


def test_write_yaml_fixture_round_trips(tmp_path, write_yaml, circle_spec_dict, make_spec):
    p = write_yaml(tmp_path, circle_spec_dict)
    assert load_spec(p)[0] == make_spec(circle_spec_dict)


_LINES = CIRCLE_TEXT.splitlines(keepends=True)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(
    st.text(max_size=200),
    st.tuples(st.integers(0, len(CIRCLE_TEXT)), st.integers(0, 40),
              st.text(alphabet=":-[]{}&*!|>'\"#,? \n\t0123456789.e_abcx", max_size=12)),
))
@pytest.mark.slow
def test_property_any_text_gives_spec_or_one_line_spec_error(case):
    if isinstance(case, tuple):  # an edit of the real config: splice text in at a point
        at, cut, ins = case
        text = CIRCLE_TEXT[:at] + ins + CIRCLE_TEXT[at + cut:]
    else:
        text = case
    try:
        spec = parse_spec_text(text, "fuzz.yaml")
    except SpecError as exc:
        msg = one_line(exc)
        assert msg.startswith("fuzz.yaml: ") and len(msg) > len("fuzz.yaml: ")
        return
    assert isinstance(spec, Spec)


# =========================================================================== HDF5 files
@pytest.fixture(scope="module")
def design_h5(circle_design) -> Path:
    return circle_design / "design.h5"


@pytest.fixture(scope="module")
def design_bytes(design_h5) -> bytes:
    return design_h5.read_bytes()


def _unsealed_copy(src, dst) -> Path:
    """The same content without pfctl's user block: what a foreign tool would write."""
    with h5py.File(src, "r") as s, h5py.File(dst, "w") as d:
        s.copy("design" if "design" in s else "sim", d)
    return Path(dst)


def _no_temp_files(directory) -> None:
    left = [p.name for p in Path(directory).iterdir() if p.name.endswith(".tmp")]
    assert not left, left


@pytest.mark.slow
def test_design_file_layout(design_h5):
    """The layout other tools read: /design datasets and attributes, sealed user block."""
    with h5py.File(design_h5, "r") as f:
        g = f["design"]
        assert set(hdf5.DESIGN_DATASETS) <= set(g.keys())
        for k in ("alpha", "b1", "b2", "b3", "mu", "region", "objective", "solver", "status",
                  "spec_yaml", "spec_sha256", "pfctl_version", "format"):
            assert k in g.attrs, k
        assert g.attrs["format"] == hdf5.DESIGN_FORMAT
        assert f.userblock_size == hdf5.USERBLOCK
        assert g["K"].shape[1:] == (3, 3) and g["P"].shape == (3, 3)
    head = design_h5.read_bytes()[: hdf5.USERBLOCK]
    assert head.startswith(hdf5.SEAL_MAGIC)
    assert hdf5.check_seal(design_h5, "design") is True


def test_design_round_trip(design_h5, tmp_path):
    d, text = hdf5.read_design(design_h5)
    assert text == CIRCLE_TEXT
    assert d.attrs["spec_sha256"] == hdf5.sha256_text(CIRCLE_TEXT)
    assert d.attrs["format"] == hdf5.DESIGN_FORMAT and d.attrs["objective"] == "max_decay"
    assert d.attrs["alpha"] > 0 and isinstance(d.attrs["solves"], int)
    assert isinstance(d.attrs["scaling_N"], list) and len(d.attrs["scaling_N"]) == 3
    target = tmp_path / "copy" / "design.h5"
    hdf5.write_design(target, d, text)
    d2, text2 = hdf5.read_design(target)
    assert text2 == text
    for k in hdf5.DESIGN_DATASETS:
        a, b = getattr(d, k), getattr(d2, k)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), k
        assert np.all(np.isfinite(a)), k
    assert d2.attrs == d.attrs
    assert d.vertices.shape == (2, 1) and d.K.shape == (2, 3, 3)
    _no_temp_files(target.parent)


def test_new_files_follow_the_umask_and_keep_an_existing_mode(tmp_path):
    """Regression: mkstemp made every output 0600 (unreadable to the group)."""
    old = os.umask(0o027)
    try:
        hdf5.write_text_atomic(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o640
    (tmp_path / "b.txt").write_text("old")
    os.chmod(tmp_path / "b.txt", 0o604)
    hdf5.write_text_atomic(tmp_path / "b.txt", "new")
    assert (tmp_path / "b.txt").read_text() == "new"
    assert stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o604


def test_atomic_write_leaves_no_temp_files(tmp_path):
    hdf5.write_text_atomic(tmp_path / "out" / "r.json", "{}")
    assert (tmp_path / "out" / "r.json").read_text() == "{}"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["r.json"]


@pytest.mark.parametrize("exc", [RuntimeError("writer broke"), KeyboardInterrupt()])
def test_atomic_write_keeps_previous_file_when_writer_raises(tmp_path, exc):
    target = tmp_path / "result.txt"
    target.write_text("previous")
    with pytest.raises(type(exc)):
        with hdf5.atomic_path(target) as tmp:
            Path(tmp).write_text("half of the new cont")
            raise exc
    assert target.read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.txt"]


def test_design_write_failing_midway_keeps_previous(design_h5, tmp_path, design_bytes):
    target = tmp_path / "design.h5"
    shutil.copy(design_h5, target)
    d, text = hdf5.read_design(design_h5)
    d.attrs["broken"] = object()  # h5py cannot store it: fails after the datasets are written
    with pytest.raises(TypeError):
        hdf5.write_design(target, d, text)
    assert target.read_bytes() == design_bytes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["design.h5"]


def test_atomic_path_unwritable_targets(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError) as info:
        hdf5.write_text_atomic(tmp_path / "file" / "sub" / "r.json", "{}")
    assert one_line(info.value).startswith(f"{tmp_path / 'file' / 'sub' / 'r.json'}: cannot write")
    (tmp_path / "verify.json").mkdir()  # regression: a raw IsADirectoryError (exit 3)
    with pytest.raises(InputError, match=r"verify\.json: cannot write here \(Is a directory\)"):
        hdf5.write_text_atomic(tmp_path / "verify.json", "{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "verify.json"]


@pytest.mark.slow  # kill test: forked writers
def test_sigkill_during_writes_never_leaves_a_partial_target(design_h5, tmp_path,
                                                             design_bytes):
    """A child rewrites design.h5 in a loop and is SIGKILLed at random moments (many land
    inside the write): the target is always a complete, sealed design; what SIGKILL can
    leave behind is only an orphaned ``.design.h5.*.tmp`` beside it."""
    import random
    import signal

    d, text = hdf5.read_design(design_h5)
    target = tmp_path / "design.h5"
    target.write_bytes(design_bytes)
    rng = random.Random(7)
    orphans = 0
    for _ in range(12):
        pid = os.fork()
        if pid == 0:  # child: write forever
            try:
                while True:
                    d.attrs["solve_time"] = rng.random()
                    hdf5.write_design(target, d, text)
            finally:
                os._exit(1)
        time.sleep(rng.uniform(0.001, 0.04))
        os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
        assert hdf5.check_seal(target, "design") is True
        d2, text2 = hdf5.read_design(target)
        assert text2 == text and np.array_equal(d2.K, d.K)
        others = [p.name for p in tmp_path.iterdir() if p.name != "design.h5"]
        assert all(n.startswith(".design.h5.") and n.endswith(".tmp") for n in others), others
        orphans = len(others)
    print(f"orphaned temp files after 12 SIGKILLs: {orphans}")
    # the next successful write removes orphans older than STALE_TEMP_SECONDS, keeps fresh
    fresh = tmp_path / ".design.h5.fresh.tmp"
    fresh.write_bytes(b"a concurrent writer")
    for p in tmp_path.glob(".design.h5.*.tmp"):
        if p != fresh:
            os.utime(p, (time.time() - 2 * hdf5.STALE_TEMP_SECONDS,) * 2)
    (tmp_path / ".other.h5.x.tmp").write_bytes(b"")
    os.utime(tmp_path / ".other.h5.x.tmp", (time.time() - 2 * hdf5.STALE_TEMP_SECONDS,) * 2)
    hdf5.write_design(target, d, text)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".design.h5.fresh.tmp",
                                                          ".other.h5.x.tmp", "design.h5"]


# --------------------------------------------------------------------------- bad files
def _read_err(path) -> str:
    with pytest.raises(InputError) as info:
        hdf5.read_design(path)
    msg = one_line(info.value)
    assert msg.startswith(str(path)), msg
    return msg


def test_missing_empty_text_and_directory(tmp_path):
    assert "no such file (expected a design written by pfctl)" in _read_err(tmp_path / "x.h5")
    (tmp_path / "empty.h5").write_bytes(b"")
    assert "unreadable or truncated HDF5 file" in _read_err(tmp_path / "empty.h5")
    (tmp_path / "text.h5").write_text("hello\n")
    assert "file signature not found" in _read_err(tmp_path / "text.h5")
    (tmp_path / "dir.h5").mkdir()
    assert "is a directory; expected a design file" in _read_err(tmp_path / "dir.h5")


def test_truncated_sealed_design(design_h5, tmp_path, design_bytes):
    for n in (100, 600, 5000, len(design_bytes) - 1):
        p = tmp_path / f"t{n}.h5"
        p.write_bytes(design_bytes[:n])
        assert "truncated, corrupted or altered design (checksum mismatch)" in _read_err(p)


def test_truncated_unsealed_design(design_h5, tmp_path):
    full = _unsealed_copy(design_h5, tmp_path / "full.h5")
    d, _ = hdf5.read_design(full)  # an unsealed but intact file is still accepted
    assert d.P.shape == (3, 3)
    raw = full.read_bytes()
    p = tmp_path / "cut.h5"
    p.write_bytes(raw[: len(raw) // 2])
    assert "unreadable or truncated HDF5 file (Unable to synchronously open file" in _read_err(p)


def test_flipped_bytes(design_h5, tmp_path, design_bytes):
    for off in (0, 5, 300, 600, len(design_bytes) // 2, len(design_bytes) - 3):
        b = bytearray(design_bytes)
        b[off] ^= 0x10
        p = tmp_path / f"f{off}.h5"
        p.write_bytes(bytes(b))
        msg = _read_err(p)
        assert "checksum mismatch" in msg or "damaged or unknown 512-byte header" in msg, msg


def test_foreign_h5_without_design_group(tmp_path):
    p = tmp_path / "foreign.h5"
    with h5py.File(p, "w") as f:
        f.create_dataset("x", data=np.arange(3.0))
    assert _read_err(p) == f"{p}: no /design group; not a pfctl design"
    with h5py.File(p, "w") as f:
        f.create_dataset("design", data=np.arange(3.0))  # a dataset, not a group
    assert "no /design group" in _read_err(p)


def test_foreign_h5_wrong_format_and_missing_datasets(design_h5, tmp_path):
    p = _unsealed_copy(design_h5, tmp_path / "u.h5")
    with h5py.File(p, "r+") as f:
        f["design"].attrs["format"] = "other-tool/3"
    assert _read_err(p) == f"{p}: format 'other-tool/3'; expected 'pfctl-design/1'"
    p = _unsealed_copy(design_h5, tmp_path / "v.h5")
    with h5py.File(p, "r+") as f:
        del f["design"]["K"], f["design"]["Kz"]
    assert _read_err(p) == f"{p}: /design lacks dataset(s) K, Kz"


def test_damaged_header(design_h5, tmp_path, design_bytes):
    b = bytearray(design_bytes)
    b[0:5] = b"xxxxx"
    p = tmp_path / "h.h5"
    p.write_bytes(bytes(b))
    assert "damaged or unknown 512-byte header; not a design as pfctl writes it" in _read_err(p)


def test_edit_without_reseal_is_refused(design_h5, tmp_path):
    p = tmp_path / "e.h5"
    shutil.copy(design_h5, p)
    with h5py.File(p, "r+") as f:
        f["design"]["P"][0, 0] *= 2
    assert "checksum mismatch" in _read_err(p)


@pytest.mark.parametrize("edit, fragment", [
    (lambda g: g.attrs.__setitem__("spec_yaml", g.attrs["spec_yaml"].replace("300.0", "301.0")),
     "the embedded spec does not match its sha256; the file was altered"),
    (lambda g: g.attrs.__delitem__("spec_yaml"),
     "the embedded spec does not match its sha256"),
    (lambda g: g["P"].__setitem__((0, 0), np.nan), "/design/P holds non-finite values"),
    (lambda g: g["W"].__setitem__((0, 1, 1), np.inf), "/design/W holds non-finite values"),
    (lambda g: (g.__delitem__("P"), g.create_dataset("P", data=np.eye(2))),
     "/design/P has shape (2, 2); expected (3, 3)"),
    (lambda g: (g.__delitem__("K"), g.create_dataset("K", data=np.zeros((3, 3, 3)))),
     "/design/K has shape (3, 3, 3); expected (2, 3, 3)"),
    (lambda g: (g.__delitem__("vertices"), g.create_dataset("vertices", data=1.0)),
     "/design/vertices has shape (); expected (corners, parameters)"),
    (lambda g: (g.__delitem__("M"), g.create_dataset("M", data=np.array([b"abc"]))),
     "/design/M has type |S3; expected numbers"),
    (lambda g: (g.__delitem__("B"), g.create_group("B")), "/design/B is not a dataset"),
    (lambda g: g.attrs.__delitem__("alpha"),
     "/design attribute alpha is None; expected a finite number"),
    (lambda g: g.attrs.__setitem__("mu", "big"),
     "/design attribute mu is 'big'; expected a finite number"),
    (lambda g: g.attrs.__setitem__("b1", np.nan), "/design attribute b1 is nan"),
    (lambda g: g.attrs.__setitem__("region", 3), "/design attribute region is 3; expected text"),
])
def test_inconsistent_design_behind_a_valid_seal(design_h5, tmp_path, edit_h5, edit, fragment):
    p = tmp_path / "d.h5"
    shutil.copy(design_h5, p)
    with edit_h5(p) as f:
        edit(f["design"])
    assert hdf5.check_seal(p, "design") is True
    msg = _read_err(p)
    assert fragment in msg, msg


# --------------------------------------------------------------------------- sim.h5
def _traj(n=5, **over):
    data = {k: np.zeros((n, 3)) if k in ("eta", "nu", "errors", "tau_cmd", "tau")
            else np.zeros((n, 2)) if k == "path_xy"
            else np.zeros((n, 6)) if k == "thrust"
            else np.linspace(0.0, 1.0, n) for k in hdf5.sim_datasets()}
    data["saturated"] = np.zeros(n, bool)
    data.update(over)
    attrs = {"status": "completed", "message": "reached t_final", "law": "feedforward",
             "tau_max": [1.0, 2.0, 3.0], "integrator_nfev": 10}
    return SimpleNamespace(data=data, attrs=attrs)


def test_sim_round_trip(tmp_path):
    t = _traj()
    hdf5.write_sim(tmp_path / "sim.h5", t, "a" * 64, "b" * 64)
    back = hdf5.read_sim(tmp_path / "sim.h5")
    data, attrs = back.data, back.attrs
    assert set(data) == set(t.data)
    for k, v in t.data.items():
        assert np.array_equal(data[k], v) and data[k].dtype == v.dtype, k
    assert attrs["tau_max"] == [1.0, 2.0, 3.0] and attrs["status"] == "completed"
    assert attrs["spec_sha256"] == "a" * 64 and attrs["design_sha256"] == "b" * 64
    assert attrs["format"] == hdf5.SIM_FORMAT
    _no_temp_files(tmp_path)


@pytest.mark.parametrize("over, fragment", [
    ({"V1": np.zeros(4)}, "/sim/V1 has shape (4,); expected 5 rows (one per sample of t)"),
    ({"tau": np.zeros((5, 3)) * np.nan}, "/sim/tau holds non-finite values"),
    ({"t": np.zeros((5, 2))}, "/sim/t has shape (5, 2); expected (samples,)"),
])
def test_sim_inconsistent(tmp_path, over, fragment):
    hdf5.write_sim(tmp_path / "sim.h5", _traj(**over), "a" * 64, "b" * 64)
    with pytest.raises(InputError) as info:
        hdf5.read_sim(tmp_path / "sim.h5")
    assert fragment in one_line(info.value)


def test_sim_attrs_required(tmp_path):
    t = _traj()
    t.attrs["tau_max"] = [1.0, 2.0]
    hdf5.write_sim(tmp_path / "sim.h5", t, "a" * 64, "b" * 64)
    with pytest.raises(InputError, match=r"attribute tau_max is \[1\.0, 2\.0\]; expected 3 "):
        hdf5.read_sim(tmp_path / "sim.h5")


def test_sim_truncated(tmp_path):
    hdf5.write_sim(tmp_path / "sim.h5", _traj(n=200), "a" * 64, "b" * 64)
    raw = (tmp_path / "sim.h5").read_bytes()
    (tmp_path / "sim.h5").write_bytes(raw[:-100])
    with pytest.raises(InputError, match="truncated, corrupted or altered simulation"):
        hdf5.read_sim(tmp_path / "sim.h5")


# --------------------------------------------------------------------------- fuzzing
@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@pytest.mark.slow
@given(data=st.data())
def test_property_corrupted_design_returns_intact_or_input_error(design_bytes, tmp_path,
                                                                  data):
    """Truncation, bit flips and zeroed runs anywhere: either InputError, or the read
    succeeds and then the file is byte-identical to the original (the seal) with finite
    arrays. Observed: all corruptions refused; successes are no-op edits (zeroing zeros)."""
    b = bytearray(design_bytes)
    kind = data.draw(st.sampled_from(["truncate", "flip", "flips", "zero"]))
    if kind == "truncate":
        b = b[: data.draw(st.integers(0, len(b) - 1))]
    elif kind == "flip":
        off = data.draw(st.integers(0, len(b) - 1))
        b[off] ^= 1 << data.draw(st.integers(0, 7))
    elif kind == "flips":
        for off in data.draw(st.lists(st.integers(0, len(b) - 1), min_size=2, max_size=10)):
            b[off] ^= 0xFF
    else:
        off = data.draw(st.integers(0, len(b) - 1))
        n = data.draw(st.integers(1, 128))
        b[off:off + n] = bytes(len(b[off:off + n]))
    p = tmp_path / "fuzz.h5"
    p.write_bytes(bytes(b))
    try:
        d, text = hdf5.read_design(p)
    except InputError as exc:
        msg = one_line(exc)
        assert msg.startswith(str(p))
        return
    assert bytes(b) == design_bytes
    assert text == CIRCLE_TEXT
    for k in hdf5.DESIGN_DATASETS:
        assert np.all(np.isfinite(getattr(d, k))), k


def test_truncated_unsealed_design_anywhere(design_h5, tmp_path):
    """Without the seal HDF5 itself must notice truncation (it does: eof < stored eof)."""
    raw = _unsealed_copy(design_h5, tmp_path / "u.h5").read_bytes()
    p = tmp_path / "cut.h5"
    for n in range(0, len(raw), max(1, len(raw) // 60)):
        p.write_bytes(raw[:n])
        with pytest.raises(InputError):
            hdf5.read_design(p)
