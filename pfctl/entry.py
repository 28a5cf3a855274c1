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

import os
import sys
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


def main(argv: list[str] | None = None, fast_exit: bool = False) -> None:
    """Run ``pfctl argv`` (``sys.argv[1:]`` when None); exits with the command's code
    (SystemExit; the installed script is :func:`console`).

    BLAS runs single-threaded unless the environment says otherwise: pfctl's matrices are
    3x3 to a few dozen rows, where threads only contend, and starting OpenBLAS's thread
    pool is half of numpy's import time (~50 ms of ~110 ms on two cores). Set before numpy
    loads (every command imports it lazily).

    ``fast_exit`` (the installed script, :func:`console`): a command line run here (one
    :func:`parse` accepts; typer's lines are untouched) runs with the collector's
    thresholds :data:`GC_THRESHOLD` and ends by :func:`_exit_now`, without the
    interpreter's teardown.
    """
    from .commands import BLAS_THREAD_VARIABLES

    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    line = None if _completing() else parse(sys.argv[1:] if argv is None else argv)
    if line is None:
        from .cli import app

        app(args=argv)
        return
    if fast_exit:
        import gc

        gc.set_threshold(*GC_THRESHOLD)
    code = _run_line(line)
    if fast_exit:
        _exit_now(code)
    sys.exit(code)


def console() -> None:
    """The installed ``pfctl`` script (and ``python -m pfctl``): :func:`main` with
    ``fast_exit``. Tests and library callers use :func:`main`, which always raises
    SystemExit."""
    main(fast_exit=True)


def _run_line(line: tuple[str, dict, dict]) -> int:
    """Run a command line :func:`parse` accepted; its exit code, typer's for the same."""
    from . import commands

    name, params, flags = line
    commands.STATE.update(flags)
    try:
        getattr(commands, name)(**params)
    except commands.Exit as exc:
        return exc.exit_code
    except KeyboardInterrupt:  # outside the workflow (typer: exit 130)
        return 130
    except EOFError:  # typer: an empty line on stderr and "Aborted!", exit 1
        commands.echo("", err=True)
        commands.echo("Aborted!", err=True)
        return 1
    except BrokenPipeError:  # typer: quietly exit 1 when stdout is closed early
        _pacify()
        return 1
    return 0


GC_THRESHOLD = (200_000, 30, 30)
"""The cyclic collector's thresholds for a command run here (mypy's own, for the same
reason): a command allocates many long-lived objects (the imports', the spec's schema) and
little cyclic garbage, and the default ``(700, 10, 10)`` spent ~10 ms of ``pfctl design``
traversing them again and again."""


FAST_EXIT_OFF = ("0", "false", "no", "off")
"""Values of ``PFCTL_FAST_EXIT`` (any case) that keep the interpreter's normal exit."""


def _exit_now(code: int) -> None:
    """End the process with ``code`` without the interpreter's teardown: its final
    collection and the clean-up of every module (numpy, h5py, cvxopt, pydantic) were ~35
    to 60 ms of ``pfctl design`` (mypy ends the same way). Nothing of Python's is lost:
    every output is written atomically and closed before the command returns, no other
    thread runs, the atexit callbacks run (logging's, h5py's, matplotlib's; a coverage
    hook's), and the standard streams are flushed here. (What a C library may have left
    in its own stdio buffer is not flushed; nothing on these paths writes to C stdout.)
    The normal exit (:func:`sys.exit`) when another thread is alive, under a profiler or
    a tracer (cProfile writes its output after the program returns), when a flush fails
    (a closed pipe: as before), or when ``PFCTL_FAST_EXIT`` is one of
    :data:`FAST_EXIT_OFF`."""
    threading = sys.modules.get("threading")
    if (os.environ.get("PFCTL_FAST_EXIT", "").strip().lower() in FAST_EXIT_OFF
            or sys.getprofile() is not None or sys.gettrace() is not None
            or (threading is not None and threading.active_count() > 1)):
        sys.exit(code)
    import atexit

    atexit._run_exitfuncs()
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
    except (OSError, ValueError):
        sys.exit(code)
    os._exit(code)


def _pacify() -> None:
    """Drop what cannot be flushed to a closed pipe at exit (click's PacifyFlushWrapper)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


if __name__ == "__main__":
    console()
