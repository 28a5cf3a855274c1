"""The bodies of ``pfctl design``, ``simulate`` and ``verify``, and the error handling of
every command, without typer: :mod:`pfctl.cli` declares the commands for typer (help,
parsing, completion) and calls these; :mod:`pfctl.entry` calls them directly for the
common command lines (typer and the pydantic TypeAdapters it builds for every argument
were ~40 ms of each command). Exit codes: 0 ok, 1 verification failed, 2 bad input,
3 infeasible design or numerical failure.
"""

from __future__ import annotations

import json
import re
import sys

from .errors import EXIT_NUMERICAL, EXIT_VERIFY_FAILED, PfctlError

STATE = {"debug": False, "quiet": False, "verbose": False}
"""The global options (``--debug``, ``--quiet``, ``--verbose``) of this command."""

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Set to 1 before numpy loads unless already set (see :func:`pfctl.entry.main`)."""


class Exit(Exception):
    """End the command with ``exit_code`` (what ``typer.Exit`` is to a typer command;
    :mod:`pfctl.cli` turns it into one)."""

    def __init__(self, exit_code: int = 0):
        super().__init__(exit_code)
        self.exit_code = exit_code


_ANSI = re.compile(r"\033\[[;?0-9]*[a-zA-Z]")


def echo(text: str, err: bool = False) -> None:
    """One line to stdout (``err``: stderr), flushed, ANSI styles stripped where the
    stream is not a terminal: what ``typer.echo`` does with a text line."""
    stream = sys.stderr if err else sys.stdout
    if stream is None:
        return
    out = f"{text}\n"
    isatty = getattr(stream, "isatty", None)
    if not (isatty is not None and isatty()):
        out = _ANSI.sub("", out)
    stream.write(out)
    stream.flush()


def say(text: str) -> None:
    """:func:`echo` unless ``--quiet``."""
    if not STATE["quiet"]:
        echo(text)


class Warnings:
    """Collects numerical warnings (numpy, scipy) of a command instead of printing them:
    one count per distinct message, at most :attr:`LIMIT` messages kept (issue 17, D10).
    They become part of the one error line, or a note under ``--verbose``."""

    LIMIT = 5

    def __init__(self):
        self.counts: dict[str, int] = {}

    def __call__(self, message, category, filename, lineno, file=None, line=None):
        text = f"{category.__name__}: {str(message).splitlines()[0] if str(message) else ''}"
        if text in self.counts or len(self.counts) < self.LIMIT:
            self.counts[text] = self.counts.get(text, 0) + 1

    def summary(self) -> str:
        return "; ".join(f"{k}" + (f" (x{n})" if n > 1 else "")
                         for k, n in self.counts.items())


def run(fn):
    """Run a workflow; turn every error into one line on stderr and its exit code
    (raised as :class:`Exit`).

    Numerical warnings are collected, not printed: an error line names them as its
    diagnosis (``numerical warnings: ...``), ``--verbose`` prints them after a success.
    A full disk and exhausted memory are one line and exit 3; nothing half-written stays
    (every output is written atomically).
    """
    import warnings

    caught = Warnings()
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = caught
        out = _run_inner(fn, caught)  # catch_warnings restores showwarning
    if caught.counts and STATE["verbose"]:
        echo(f"pfctl: note: numerical warnings: {caught.summary()}", err=True)
    return out


def _print_traceback() -> None:
    import traceback  # only for --debug (its import is ~2 ms of every command's start)

    traceback.print_exc()


def _fail(exc, code: int, text: str, caught):
    if STATE["debug"]:
        _print_traceback()
    if caught.counts:
        text += f" (numerical warnings: {caught.summary()})"
    echo(f"pfctl: error: {text}", err=True)
    raise Exit(code) from None


def _run_inner(fn, caught):
    try:
        return fn()
    except PfctlError as exc:
        _fail(exc, exc.exit_code, str(exc), caught)
    except MemoryError:
        _fail(None, EXIT_NUMERICAL, "out of memory; nothing was written (the spec asks for "
                                    "more than this machine has: lower its sizes, see "
                                    "docs/spec.md)", caught)
    except ArithmeticError as exc:  # OverflowError, ZeroDivisionError, FloatingPointError
        _fail(exc, EXIT_NUMERICAL, f"numerical failure ({type(exc).__name__}: "
                                   f"{str(exc).splitlines()[0] if str(exc) else ''}); "
                                   "nothing was written: the spec's numbers are too "
                                   "extreme for float64", caught)
    except OSError as exc:
        from .io.hdf5 import is_disk_full

        if is_disk_full(exc):
            _fail(exc, EXIT_NUMERICAL, "the disk is full; nothing was written (free some "
                                       "space and run again)", caught)
        raise
    except KeyboardInterrupt:
        echo("pfctl: interrupted; finished outputs are intact", err=True)
        raise Exit(130) from None
    except Exit:
        raise
    except Exception as exc:  # an unexpected failure: still one line, exit 3
        typer = sys.modules.get("typer")
        if typer is not None and isinstance(exc, typer.Exit):
            raise  # typer's own exit, raised inside a workflow run by the typer CLI
        if STATE["debug"]:
            _print_traceback()
        msg = str(exc).splitlines()[0] if str(exc) else ""
        echo(f"pfctl: internal error: {type(exc).__name__}: {msg} "
             "(rerun with --debug for the traceback)", err=True)
        raise Exit(EXIT_NUMERICAL) from None


def fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


DESIGN_KEYS = ("file", "objective", "lmi_form", "alpha", "input_bound", "margin_c2",
               "margin_c3", "b1", "b2", "b3", "mu", "region", "kz_mode", "K_norm_max",
               "P_condition", "solver", "status", "solves", "solve_time")
SIMULATE_KEYS = ("run", "law", "plant", "t_end", "final_abs_y1", "max_abs_y1",
                 "peak_force_over_capacity", "saturated_fraction", "method",
                 "rhs_evaluations", "wall_time")


def design(config, out=None, as_json: bool = False) -> None:
    """``pfctl design CONFIG [--out DIR] [--json]``."""
    from . import workflows

    summary = run(lambda: workflows.run_design(config, out))
    if as_json:
        echo(json.dumps(summary, indent=2))
        return
    say("design: certified (rechecked in SI)")
    for k in DESIGN_KEYS:
        say(f"  {k:<12} {fmt(summary[k])}")
    if STATE["verbose"]:
        for v, a in zip(summary["vertices"], summary["decay_per_vertex"]):
            say(f"  vertex {v}: certified decay {a:.6g} 1/s")
        for k, v in summary.get("sampled", {}).items():  # sampled-data certificate [s, -]
            say(f"  sampled {k:<28} {fmt(v)}")


def simulate(target=None, no_plot: bool = False, as_json: bool = False) -> None:
    """``pfctl simulate [TARGET] [--no-plot] [--json]``."""
    from . import workflows

    summary = run(lambda: workflows.run_simulation(target, plot=not no_plot))
    if as_json:
        echo(json.dumps(summary, indent=2))
        return
    say(f"simulate: {summary['status']} ({summary['message']})")
    for k in SIMULATE_KEYS:
        say(f"  {k:<26} {fmt(summary[k])}")
    for f in summary["files"]:
        say(f"  wrote {f}")


def verify(target=None, as_json: bool = False, junit=None) -> None:
    """``pfctl verify [TARGET] [--json] [--junit FILE]``; :class:`Exit` 1 unless every
    check passes."""
    from . import workflows
    from .verify import table

    checks, report = run(lambda: workflows.run_verify(target, junit))
    if as_json:
        echo(json.dumps(report, indent=2, default=float))
    else:
        say(table(checks))
        say(f"overall: {report['overall']}  (wrote {report['run']}/verify.json)")
    if report["overall"] != "pass":  # a Status, which compares equal to its string
        raise Exit(EXIT_VERIFY_FAILED)
