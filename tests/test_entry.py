"""pfctl.entry: the console script runs the common command lines without typer, with the
meaning typer gives them, and leaves every other line to typer."""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import typer

from pfctl import entry
from pfctl.cli import app

from conftest import CIRCLE


def _protected(ctx):
    """The command name and what follows it, as the group keeps them (click's name)."""
    for name in ("_protected_args", "protected_args"):
        got = getattr(ctx, name, None)
        if got:
            return list(got)
    return []


def typer_reading(argv):
    """``(command, parameters, global flags)`` as typer's own parser reads ``argv``
    (the app's click group; nothing is run), or the exit code of its refusal."""
    group = typer.main.get_command(app)
    try:
        ctx = group.make_context("pfctl", list(argv))
        name, cmd, rest = group.resolve_command(ctx, [*_protected(ctx), *ctx.args])
        sub = cmd.make_context(name, rest, parent=ctx)
    except typer.Exit as exc:
        return exc.exit_code
    except Exception as exc:  # click's usage errors
        return getattr(exc, "exit_code", "error")
    flags = {k: v for k, v in ctx.params.items() if k != "version"}
    return name, dict(sub.params), flags


HANDLED = [
    ["simulate", "results/paper_circle", "--no-plot"],
    ["simulate"],
    ["simulate", "--no-plot", "run dir with spaces", "--json"],
    ["-q", "simulate", "results/x"],
    ["--debug", "--verbose", "-v", "simulate", "--json", "r"],
    ["design", "configs/paper_circle.yaml"],
    ["design", "c.yaml", "--out", "o", "--json"],
    ["design", "-o", "out dir", "c.yaml"],
    ["--quiet", "design", "--json", "c.yml", "-o", "x/y"],
    ["verify"],
    ["verify", "results/r", "--junit", "j.xml", "--json"],
    ["verify", "--junit", "j.xml"],
    ["simulate", "café/ü"],
]


@pytest.mark.parametrize("argv", HANDLED, ids=" ".join)
def test_handled_lines_read_as_typer_reads_them(argv):
    mine = entry.parse(argv)
    assert mine is not None, argv
    assert mine == typer_reading(argv)
    name, params, _ = mine
    assert all(isinstance(v, (bool, Path)) or v is None for v in params.values())


LEFT_TO_TYPER = [
    [], ["--help"], ["--version"], ["simulate", "--help"], ["design", "--help"],
    ["design"],  # missing argument: typer's usage error
    ["simulate", "a", "b"],  # a second argument
    ["simulate", "--no-plot", "--no-plot"],  # repeated
    ["design", "c.yaml", "--out"],  # an option without its value
    ["design", "c.yaml", "--out=o"], ["design", "c.yaml", "-oo"],
    ["design", "c.yaml", "--out", "-x"],
    ["simulate", "--", "r"], ["simulate", "-"], ["simulate", ""], ["simulate", "-1"],
    ["simulate", "--quiet", "r"],  # a global flag after the command: typer's error
    ["-qv", "simulate"], ["--debug=1", "simulate"],
    ["simulat", "r"], ["export", "r", "--format", "c"], ["init"], ["sweep", "s.yaml"],
    ["simulate", "--no-plots", "r"], ["verify", "--junit"],
]


@pytest.mark.parametrize("argv", LEFT_TO_TYPER, ids=lambda a: " ".join(a) or "(none)")
def test_other_lines_are_left_to_typer(argv):
    assert entry.parse(argv) is None


def _run(argv, cwd, **kw):
    return subprocess.run([sys.executable, "-m", "pfctl", *argv], cwd=cwd,
                          capture_output=True, text=True, timeout=600, **kw)


def test_fast_and_typer_paths_agree_on_real_runs(circle_design, copy_run, cli, tmp_path):
    """The same simulate and a bad design through the console script (entry's path) and
    through typer (CliRunner on pfctl.cli.app): the same output and exit code."""
    run = copy_run(circle_design)
    fast = _run(["simulate", str(run), "--no-plot", "--json"], tmp_path)
    slow = cli("simulate", run, "--no-plot", "--json")
    assert fast.returncode == slow.exit_code == 0, (fast.stderr, slow.stderr)
    a, b = json.loads(fast.stdout), json.loads(slow.stdout)
    a.pop("wall_time"), b.pop("wall_time")
    assert a == b
    quiet = _run(["-q", "simulate", str(run), "--no-plot"], tmp_path)
    assert quiet.returncode == 0 and quiet.stdout == "" and quiet.stderr == ""
    bad = tmp_path / "bad.yaml"
    bad.write_text(CIRCLE.read_text().replace("radius: 300.0", "radius: -300.0", 1))
    fast = _run(["design", str(bad), "--out", str(tmp_path / "o")], tmp_path)
    slow = cli("design", bad, "--out", tmp_path / "o")
    assert fast.returncode == slow.exit_code == 2
    assert fast.stderr == slow.stderr and fast.stderr.count("\n") == 1
    assert fast.stdout == slow.stdout == ""
    assert not (tmp_path / "o").exists()
    none = _run(["verify", str(tmp_path / "nothing")], tmp_path)
    assert none.returncode == 2 and none.stderr == cli("verify", tmp_path / "nothing").stderr


def test_console_script_skips_typer_and_pydantic(circle_design, copy_run, tmp_path):
    """The point of the fast path: a simulate of a designed run imports no typer (nor
    pydantic, YAML, scipy, matplotlib, picos: the spec is read back as records,
    pfctl.specstore, and pfctl.spec is imported for annotations only)."""
    run = copy_run(circle_design)
    code = ("import sys; sys.argv = ['pfctl', 'simulate', sys.argv[1], '--no-plot']\n"
            "from pfctl.entry import main\n"
            "try:\n    main()\nexcept SystemExit as e:\n    assert e.code == 0, e.code\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & "
            "{'typer', 'pydantic', 'yaml', 'scipy', 'matplotlib', 'picos'}))")
    res = subprocess.run([sys.executable, "-c", code, str(run)], cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    loaded = json.loads(res.stdout.strip().splitlines()[-1].replace("'", '"'))
    assert loaded == [], loaded


PATH_DEFAULTS = {"exists": False, "file_okay": True, "dir_okay": True, "writable": False,
                 "readable": True, "resolve_path": False, "allow_dash": False,
                 "path_type": None}
"""The click Path settings :func:`entry.parse` reproduces (an existing path must be
readable, nothing else is checked); a command that declares anything else must not be
parsed there."""


def _declared(param):
    """What a typer parameter declares that changes how a command line reads."""
    info = param.type_descriptor.parameter_info
    return {"opts": sorted(param.opts), "default": param.default,
            "envvar": (param.envvar, info.envvar), "callback": (param.callback, info.callback),
            "parser": (info.parser, getattr(info, "click_type", None)),
            "nargs": param.nargs, "multiple": param.multiple,
            "flag": getattr(param, "is_flag", None),
            "path": {k: getattr(info, k, None) for k in PATH_DEFAULTS}}


def test_fast_commands_are_the_apps_declarations():
    """entry.COMMANDS and GLOBAL_FLAGS against cli.py's declarations: a parameter added,
    renamed, given an envvar, a callback or other Path rules in cli.py fails here until the
    fast path reads it the same way (or leaves the command to typer)."""
    group = typer.main.get_command(app)
    flag_opts = {opt for p in group.params if p.name != "version" for opt in p.opts}
    assert flag_opts == set(entry.GLOBAL_FLAGS)
    for p in group.params:
        if p.name != "version":
            assert {entry.GLOBAL_FLAGS[o] for o in p.opts} == {p.name}
            assert _declared(p)["envvar"] == (None, None) and p.default is False
    path_rules = {**PATH_DEFAULTS}
    for name, ((arg, required), flags, options) in entry.COMMANDS.items():
        declared = {p.name: (p, _declared(p)) for p in group.commands[name].params}
        expected = {arg, *flags.values(), *options.values()}
        assert set(declared) == expected, name
        for pname, (param, got) in declared.items():
            common = {"envvar": (None, None), "callback": (None, None),
                      "parser": (None, None), "nargs": 1, "multiple": False,
                      "path": path_rules}
            assert {k: got[k] for k in common} == common, (name, pname)
            if pname == arg:
                assert type(param).__name__ == "TyperArgument" and param.required == required
                assert param.default is None
            elif pname in flags.values():
                assert got["flag"] is True and got["default"] is False
                assert sorted(o for o, d in flags.items() if d == pname) == got["opts"]
            else:
                assert got["flag"] is False and got["default"] is None
                assert sorted(o for o, d in options.items() if d == pname) == got["opts"]


def test_unreadable_existing_path_left_to_typer(tmp_path, monkeypatch):
    """click refuses an existing path it may not read (readable=True); so does parse."""
    run = tmp_path / "run"
    run.mkdir()
    assert entry.parse(["simulate", str(run)]) is not None
    real_access = entry.os.access
    monkeypatch.setattr(entry.os, "access",
                        lambda p, mode: False if Path(p) == run else real_access(p, mode))
    assert entry.parse(["simulate", str(run)]) is None
    assert entry.parse(["verify", "--junit", str(run)]) is None
    assert entry.parse(["simulate", str(tmp_path / "absent")]) is not None


_HOOKED = ("import atexit, gc, sys, threading, time\n"
           "class Teardown:\n"
           "    def __del__(self):\n"
           "        print('teardown', gc.get_threshold(), file=sys.stderr)\n"
           "t = Teardown()\n"
           "atexit.register(lambda: sys.stderr.write('atexit '))\n"
           "if sys.argv[1] == 'thread':\n"
           "    threading.Thread(target=time.sleep, args=(600,), daemon=True).start()\n"
           "sys.stderr.write('pending ')\n"
           "sys.argv = ['pfctl', *sys.argv[2:]]\n"
           "from pfctl.entry import {fn}\n{fn}()\n")


def _hooked(fn, mode, argv, cwd, env=None):
    """``pfctl argv`` through ``pfctl.entry.<fn>`` in a fresh interpreter with
    block-buffered streams, which writes ``pending`` (unterminated) to stderr first, has
    an atexit hook that writes ``atexit``, and an object of ``__main__`` that prints
    ``teardown`` and the collector's thresholds when the teardown deletes it."""
    env = {**{k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"},
           **(env or {})}
    return subprocess.run([sys.executable, "-c", _HOOKED.format(fn=fn), mode, *argv],
                          cwd=cwd, capture_output=True, text=True, timeout=600, env=env)


def test_console_ends_without_teardown_and_loses_nothing(circle_design, copy_run,
                                                         tmp_path):
    """The installed script (:func:`entry.console`) ends a command run here by os._exit:
    the same exit code, the whole of stdout and stderr through pipes (flushed, though
    block-buffered), the atexit callbacks run, and no teardown; the teardown runs with
    ``PFCTL_FAST_EXIT=0`` (or ``off``), with a second thread alive, under a profiler, and
    always under :func:`entry.main`. The collector's thresholds are
    :data:`entry.GC_THRESHOLD` under ``console`` only."""
    run = copy_run(circle_design)
    line = ["simulate", str(run), "--no-plot", "--json"]
    fast = _hooked("console", "-", line, tmp_path)
    assert fast.returncode == 0, fast.stderr
    assert fast.stderr == "pending atexit "
    summary = json.loads(fast.stdout)
    assert summary["run"] and (run / "sim.h5").is_file()
    default = str(gc.get_threshold())
    for fn, mode, env, want in (
            ("console", "-", {"PFCTL_FAST_EXIT": "0"}, str(entry.GC_THRESHOLD)),
            ("console", "-", {"PFCTL_FAST_EXIT": "Off"}, str(entry.GC_THRESHOLD)),
            ("console", "thread", None, str(entry.GC_THRESHOLD)),
            ("main", "-", None, default)):
        slow = _hooked(fn, mode, line, tmp_path, env)
        assert slow.returncode == 0, slow.stderr
        assert json.loads(slow.stdout).keys() == summary.keys()
        assert slow.stderr == f"pending atexit teardown {want}\n", (fn, mode, env)
    prof = subprocess.run([sys.executable, "-c", "import cProfile, sys\n"
                           "sys.argv = ['pfctl', *sys.argv[1:]]\n"
                           "from pfctl.entry import console\n"
                           "cProfile.run('console()', sys.argv[-1] + '.prof')\n", *line],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert prof.returncode == 0, prof.stderr
    assert (tmp_path / f"{line[-1]}.prof").is_file()  # the profiler's output is written
    bad = tmp_path / "bad.yaml"
    bad.write_text(CIRCLE.read_text().replace("radius: 300.0", "radius: -300.0", 1))
    out = {fn: _hooked(fn, "-", ["design", str(bad), "--out", str(tmp_path / "o")],
                       tmp_path) for fn in ("console", "main")}
    assert out["console"].returncode == out["main"].returncode == 2
    assert out["console"].stdout == out["main"].stdout == ""
    assert out["console"].stderr.startswith("pending pfctl: error: ")
    assert out["console"].stderr.endswith("\natexit ")  # the one line, and no teardown
    assert out["main"].stderr.startswith(out["console"].stderr)
    assert not (tmp_path / "o").exists()
