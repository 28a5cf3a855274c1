"""pfctl.entry: the console script runs the common command lines without typer, with the
meaning typer gives them, and leaves every other line to typer."""

from __future__ import annotations

import json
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


def _plugin_dir(root: Path) -> Path:
    """A distribution on a sys.path directory that declares a real pydantic plugin: it
    records the name of every model whose validator pydantic builds into ``seen.txt``."""
    root.mkdir()
    (root / "pfctl_probe_plugin.py").write_text(
        "import os\n"
        "class Probe:\n"
        "    def new_schema_validator(self, schema, schema_type, path, kind, config, "
        "settings):\n"
        "        with open(os.environ['PROBE_OUT'], 'a') as fh:\n"
        "            fh.write(path.name + '\\n')\n"
        "        return None, None, None\n"
        "plugin = Probe()\n")
    info = root / "pfctl_probe_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: pfctl-probe-plugin\n"
                                   "Version: 0.1\n")
    (info / "entry_points.txt").write_text("[pydantic]\nprobe = pfctl_probe_plugin:plugin\n")
    return root


def test_no_pydantic_plugins_reads_what_importlib_metadata_finds(tmp_path, monkeypatch):
    """no_pydantic_plugins against importlib.metadata: this environment declares none; a
    directory with a plugin's distribution, a zip or an egg on sys.path, or another
    metadata finder, each makes it answer False (pydantic then looks itself)."""
    import importlib.metadata as md

    assert entry.no_pydantic_plugins() is (not md.entry_points(group="pydantic"))
    assert entry.no_pydantic_plugins()  # the test environment has none
    plugins = _plugin_dir(tmp_path / "site")
    monkeypatch.syspath_prepend(str(plugins))
    assert [e.name for e in md.entry_points(group="pydantic")] == ["probe"]  # real
    assert not entry.no_pydantic_plugins()
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p != str(plugins)])
    assert entry.no_pydantic_plugins()
    for odd in (tmp_path / "lib.zip", tmp_path / "x.egg"):
        odd.write_bytes(b"PK\x05\x06" + bytes(18))  # an empty zip archive
        monkeypatch.setattr(sys, "path", [str(odd), *sys.path])
        assert not entry.no_pydantic_plugins()
        monkeypatch.setattr(sys, "path", sys.path[1:])
    assert entry.no_pydantic_plugins()

    class Finder:
        @staticmethod
        def find_distributions(context=None):
            return iter(())

    monkeypatch.setattr(sys, "meta_path", [*sys.meta_path, Finder])
    assert not entry.no_pydantic_plugins()


def _design_bad_spec(tmp_path, env):
    """``pfctl design`` of a spec that validation refuses (pydantic builds the model)."""
    bad = tmp_path / "bad.yaml"
    bad.write_text(CIRCLE.read_text().replace("K1:", "K1: -1\n  K1_was:", 1))
    code = ("import os, sys; sys.argv = ['pfctl', 'design', sys.argv[1], '--out', "
            "sys.argv[2]]\nfrom pfctl.entry import main\ntry:\n    main()\n"
            "except SystemExit as e:\n    print(e.code, os.environ.get("
            "'PYDANTIC_DISABLE_PLUGINS'), 'importlib.metadata' in sys.modules)\n")
    res = subprocess.run([sys.executable, "-c", code, str(bad), str(tmp_path / "o")],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600,
                         env=env)
    assert "guidance.K1_was" in res.stderr or "guidance.K1" in res.stderr, res.stderr
    return res.stdout.split()


def test_console_script_keeps_installed_pydantic_plugins(tmp_path):
    """Without a plugin the console script switches pydantic's plugins off (nothing for
    pydantic to find); with one installed, pydantic loads and runs it as before, and a
    PYDANTIC_DISABLE_PLUGINS the user set is left alone."""
    import os

    env = {k: v for k, v in os.environ.items() if k != "PYDANTIC_DISABLE_PLUGINS"}
    # plugins off: nor is importlib.metadata imported (pydantic's loader is a stand-in)
    assert _design_bad_spec(tmp_path, env) == ["2", "__all__", "False"]
    seen = tmp_path / "seen.txt"
    plugins = _plugin_dir(tmp_path / "site")
    env_plugin = {**env, "PYTHONPATH": str(plugins), "PROBE_OUT": str(seen)}
    assert _design_bad_spec(tmp_path, env_plugin) == ["2", "None", "True"]
    assert "Spec" in seen.read_text().split()  # the plugin saw the spec's validator
    seen.unlink()
    code, var, _ = _design_bad_spec(tmp_path, {**env_plugin,
                                                "PYDANTIC_DISABLE_PLUGINS": "probe"})
    assert (code, var) == ("2", "probe") and not seen.exists()
    assert _design_bad_spec(tmp_path, {**env_plugin, "PYDANTIC_DISABLE_PLUGINS": "1"}) \
        == ["2", "1", "False"] and not seen.exists()


def test_plugin_loader_stand_in_hands_over_to_pydantic(tmp_path):
    """The stand-in answers "no plugins" only while the variable says so: switched back
    on, pydantic's own loader is imported in its place and loads the installed plugin
    for the next model; other names of the module are the real module's."""
    import os

    seen = tmp_path / "seen.txt"
    code = (
        "import os, sys\n"
        "os.environ['PYDANTIC_DISABLE_PLUGINS'] = '__all__'\n"
        "from pfctl import entry\n"
        "sys.meta_path.insert(0, entry._PluginsOff())\n"
        "from pydantic import BaseModel\n"
        "class First(BaseModel):\n    x: int\n"
        "First(x=1)\n"
        "stand = sys.modules[entry.PYDANTIC_LOADER]\n"
        "import pydantic.plugin\n"
        "assert pydantic.plugin._loader is stand and type(stand) is entry._LoaderStandIn\n"
        "assert 'importlib.metadata' not in sys.modules\n"
        "os.environ['PYDANTIC_DISABLE_PLUGINS'] = ''\n"
        "class Second(BaseModel):\n    y: int\n"
        "Second(y=1)\n"
        "real = sys.modules[entry.PYDANTIC_LOADER]\n"
        "assert real is not stand and pydantic.plugin._loader is real\n"
        "assert stand.PYDANTIC_ENTRY_POINT_GROUP == 'pydantic'\n"
        "assert stand.get_plugins() is not () and real._plugins\n"
        "print('ok')\n")
    env = {**os.environ, "PYTHONPATH": str(_plugin_dir(tmp_path / "site")),
           "PROBE_OUT": str(seen)}
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=600, env=env)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr
    assert seen.read_text().split() == ["Second"]
