"""The ``pfctl`` console script: the common command lines run without typer.

``pfctl [--debug] [-q|--quiet] [-v|--verbose] COMMAND ARGS`` for ``design``, ``simulate``
and ``verify``, written as their help shows them (each option as its own token, a value
as the next token, no ``--``), is parsed here and run by :mod:`pfctl.commands`: typer's
import and the pydantic TypeAdapters it builds to coerce every argument were ~40 ms of
each such command (issue 16). Every other command line (``--help``, ``--version``,
``export``, ``init``, ``sweep``, anything unusual or wrong, shell completion) goes to the
typer app :mod:`pfctl.cli` unchanged, which reads the same arguments the same way: the
lines handled here are only those whose meaning cannot differ (tests/test_entry.py runs
both on the same lines).
"""

from __future__ import annotations

import importlib
import importlib.machinery
import os
import sys
import types
from pathlib import Path

GLOBAL_FLAGS = {"--debug": "debug", "--quiet": "quiet", "-q": "quiet",
                "--verbose": "verbose", "-v": "verbose"}
"""The app's own flags (before the command name)."""

COMMANDS: dict[str, tuple[tuple[str, bool], dict[str, str], dict[str, str]]] = {
    "design": (("config", True), {"--json": "as_json"}, {"--out": "out", "-o": "out"}),
    "simulate": (("target", False), {"--no-plot": "no_plot", "--json": "as_json"}, {}),
    "verify": (("target", False), {"--json": "as_json"}, {"--junit": "junit"}),
}
"""Per command: its one argument (name, required), its flags and its options that take
a path (option -> parameter), as :mod:`pfctl.cli` declares them."""


def parse(argv: list[str]) -> tuple[str, dict, dict] | None:
    """``(command, parameters, global flags)`` of a command line this module runs, or
    None for any line it leaves to typer. Paths become :class:`pathlib.Path`, as typer's
    coercion makes them."""
    flags = dict.fromkeys(("debug", "quiet", "verbose"), False)
    i = 0
    while i < len(argv) and argv[i] in GLOBAL_FLAGS:
        flags[GLOBAL_FLAGS[argv[i]]] = True
        i += 1
    if i >= len(argv) or argv[i] not in COMMANDS:
        return None
    name = argv[i]
    (arg, required), cmd_flags, cmd_options = COMMANDS[name]
    params: dict = {arg: None}
    params.update(dict.fromkeys(cmd_flags.values(), False))
    params.update(dict.fromkeys(cmd_options.values(), None))
    seen: set[str] = set()
    rest = argv[i + 1:]
    j = 0
    while j < len(rest):
        tok = rest[j]
        if not tok or tok == "-" or tok.startswith("-") and tok not in cmd_flags \
                and tok not in cmd_options:
            return None  # "--", "-x", "--out=...", "-oX", a negative number, "": typer's
        if tok in cmd_flags or tok in cmd_options:
            dest = cmd_flags.get(tok) or cmd_options[tok]
            if dest in seen:
                return None  # repeated: typer's rules
            seen.add(dest)
            if tok in cmd_flags:
                params[dest] = True
            else:
                if j + 1 >= len(rest) or not rest[j + 1] or rest[j + 1].startswith("-"):
                    return None
                params[dest] = Path(rest[j + 1])
                j += 1
        else:
            if arg in seen:
                return None  # a second argument: typer's error
            seen.add(arg)
            params[arg] = Path(tok)
        j += 1
    if required and arg not in seen:
        return None
    if any(isinstance(v, Path) and not _readable_or_absent(v) for v in params.values()):
        return None  # typer's Path check refuses an existing path it may not read
    return name, params, flags


PYDANTIC_PLUGINS_VARIABLE = "PYDANTIC_DISABLE_PLUGINS"
"""pydantic's documented switch: ``__all__`` loads no plugin (pydantic.plugin._loader)."""


def no_pydantic_plugins() -> bool:
    """True when no distribution on ``sys.path`` can declare a pydantic plugin.

    What :func:`importlib.metadata.entry_points` would search, read without importing it:
    the ``entry_points.txt`` of every ``*.dist-info`` / ``*.egg-info`` directory of every
    ``sys.path`` directory; a plugin is an entry point of the group ``pydantic``, so a file
    without the word ``pydantic`` declares none. Anything this does not read as
    importlib.metadata does (another metadata finder on ``sys.meta_path``, a zip or egg on
    ``sys.path``, a path that is not a string) answers False: pydantic then looks itself.
    """
    from importlib.machinery import PathFinder

    if any(getattr(f, "find_distributions", None) is not None and f is not PathFinder
           for f in sys.meta_path):
        return False
    for entry in sys.path:
        if not isinstance(entry, str) or entry.lower().endswith(".egg"):
            return False
        try:
            names = os.listdir(entry or ".")
        except OSError:
            if os.path.isfile(entry):  # a zip archive: importlib.metadata reads inside
                return False
            continue  # absent or not a directory (a path hook's name): no distributions
        for name in names:
            if not name.lower().endswith((".dist-info", ".egg-info")):
                continue
            try:
                with open(os.path.join(entry or ".", name, "entry_points.txt"), "rb") as fh:
                    if b"pydantic" in fh.read():
                        return False
            except OSError:  # no entry points (or unreadable: importlib.metadata skips it)
                continue
    return True


PLUGINS_OFF = ("__all__", "1", "true")
"""The values of :data:`PYDANTIC_PLUGINS_VARIABLE` for which pydantic loads no plugin."""

PYDANTIC_LOADER = "pydantic.plugin._loader"
"""pydantic's plugin loader: it imports importlib.metadata (~12 ms CPU: email, zipfile,
csv, ...) at its own import, even when plugins are off."""


class _PluginsOff:
    """Imports :data:`PYDANTIC_LOADER` as a stand-in while plugins are off (installed by
    :func:`prepare` only then): its ``get_plugins()`` reads the variable as pydantic's does
    and returns no plugins while it is off; once it is not (or for any other name of the
    module), the real loader is imported and answers from then on. pydantic calls only
    ``get_plugins`` (pydantic.plugin._schema_validator), at each model build. (A finder
    and loader by protocol: importlib.abc would import importlib.resources.)"""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != PYDANTIC_LOADER:
            return None
        if self in sys.meta_path:  # once: the real module is found as usual after this
            sys.meta_path.remove(self)
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec):
        return _LoaderStandIn(spec.name)

    def exec_module(self, module):
        pass


class _LoaderStandIn(types.ModuleType):
    """The stand-in module (:class:`_PluginsOff`)."""

    def get_plugins(self):
        if os.environ.get(PYDANTIC_PLUGINS_VARIABLE) in PLUGINS_OFF:
            return ()
        return self.real().get_plugins()

    def real(self) -> types.ModuleType:
        """pydantic's own loader, imported in place of this stand-in."""
        if sys.modules.get(self.__name__) is self:
            del sys.modules[self.__name__]
        return importlib.import_module(self.__name__)

    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.real(), name)


def _readable_or_absent(path: Path) -> bool:
    """What click's ``Path(exists=False, readable=True)`` accepts: a path that does not
    exist, or one this process may read."""
    try:
        return not os.path.exists(path) or os.access(path, os.R_OK)
    except (OSError, ValueError):  # an unusable name: typer decides
        return False


def _completing() -> bool:
    """Shell completion asked for (click reads ``_<PROG>_COMPLETE``): typer's."""
    return any(k.startswith("_") and k.endswith("_COMPLETE") for k in os.environ)


def prepare(command: str | None) -> None:
    """Set up this process for ``command`` (None: a line left to typer).

    BLAS runs single-threaded unless the environment says otherwise: pfctl's matrices are
    3x3 to a few dozen rows, where threads only contend, and starting OpenBLAS's thread
    pool is half of numpy's import time (~50 ms of ~110 ms on two cores). Set before numpy
    loads (every command imports it lazily).

    pydantic's plugins are switched off (``PYDANTIC_DISABLE_PLUGINS``) when no installed
    distribution can declare one (:func:`no_pydantic_plugins`): pydantic would find none,
    after reading every distribution's entry points (~3 ms) at the first validation.
    While they are off, pydantic's plugin loader is a stand-in (:class:`_PluginsOff`):
    the real one imports importlib.metadata (~12 ms) to find none. (Not for ``simulate``,
    which reads a stored spec without pydantic.)
    """
    from .commands import BLAS_THREAD_VARIABLES

    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    if command == "simulate":
        return
    if PYDANTIC_PLUGINS_VARIABLE not in os.environ and no_pydantic_plugins():
        os.environ[PYDANTIC_PLUGINS_VARIABLE] = "__all__"
    if os.environ.get(PYDANTIC_PLUGINS_VARIABLE) in PLUGINS_OFF \
            and PYDANTIC_LOADER not in sys.modules \
            and not any(isinstance(f, _PluginsOff) for f in sys.meta_path):
        sys.meta_path.insert(0, _PluginsOff())


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: exits with the command's code (the process set up by
    :func:`prepare` first)."""
    line = None if _completing() else parse(sys.argv[1:] if argv is None else argv)
    prepare(None if line is None else line[0])
    if line is None:
        from .cli import app

        app(args=argv)
        return
    from . import commands

    name, params, flags = line
    commands.STATE.update(flags)
    try:
        getattr(commands, name)(**params)
    except commands.Exit as exc:
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:  # outside the workflow (typer: exit 130)
        sys.exit(130)
    except EOFError:  # typer: an empty line on stderr and "Aborted!", exit 1
        commands.echo("", err=True)
        commands.echo("Aborted!", err=True)
        sys.exit(1)
    except BrokenPipeError:  # typer: quietly exit 1 when stdout is closed early
        _pacify()
        sys.exit(1)
    sys.exit(0)


def _pacify() -> None:
    """Drop what cannot be flushed to a closed pipe at exit (click's PacifyFlushWrapper)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


if __name__ == "__main__":
    main()
