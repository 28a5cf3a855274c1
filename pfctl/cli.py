"""The ``pfctl`` command line: a few lines around one workflow call per command.

Heavy modules (numpy, scipy, picos, h5py, matplotlib) are imported inside the commands so
that ``pfctl --help`` stays fast. The bodies of ``design``, ``simulate`` and ``verify`` and
the error handling are in :mod:`pfctl.commands` (typer-free), which the console script
(:func:`pfctl.entry.main`) calls directly for the common command lines; everything else
(help, completion, any other form) goes through this typer app. Exit codes: 0 ok, 1
verification failed, 2 bad input, 3 infeasible design or numerical failure.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from . import __version__, commands
from .commands import BLAS_THREAD_VARIABLES  # noqa: F401 - re-exported
from .commands import STATE as _state  # the same dict

app = typer.Typer(
    add_completion=False, no_args_is_help=True, rich_markup_mode=None,
    help="Design and verify path-following controllers for fully actuated marine vessels "
         "(Kaminer, Yakimenko, Pascoal, IFAC 2005), as printed and corrected.\n\n"
         "Example: pfctl design configs/paper_circle.yaml && pfctl simulate && pfctl verify",
)


def _version(value: bool):
    if value:
        typer.echo(f"pfctl {__version__}")
        raise typer.Exit()


@app.callback()
def main_options(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks of errors."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print errors only."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Print more detail."),
):
    commands.STATE.update(debug=debug, quiet=quiet, verbose=verbose)


def _call(fn, *args):
    """``fn(*args)`` with :class:`pfctl.commands.Exit` as ``typer.Exit``."""
    try:
        return fn(*args)
    except commands.Exit as exc:
        raise typer.Exit(exc.exit_code) from None


def _run(fn):
    """:func:`pfctl.commands.run` (one error line, its exit code as ``typer.Exit``)."""
    return _call(commands.run, fn)


_say = commands.say


@app.command()
def design(
    config: Path = typer.Argument(..., help="YAML spec, e.g. configs/paper_circle.yaml"),
    out: Optional[Path] = typer.Option(None, "--out", "-o",
                                       help="Run directory (default results/<config stem>)"),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
):
    """Solve the vertex LMIs (C.2) and the Kz condition (C.3); write DIR/design.h5.

    Example: pfctl design configs/paper_circle.yaml --out results/circle
    """
    _call(commands.design, config, out, as_json)


@app.command()
def simulate(
    target: Optional[Path] = typer.Argument(
        None, help="RUN_DIR with design.h5, or a CONFIG (designs first if needed); "
                   "default: the most recent run"),
    no_plot: bool = typer.Option(False, "--no-plot", help="Skip the PNG figures."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
):
    """Integrate the closed loop; write RUN_DIR/sim.h5 and the plots.

    Example: pfctl simulate results/paper_circle --no-plot
    """
    _call(commands.simulate, target, no_plot, as_json)


@app.command()
def verify(
    target: Optional[Path] = typer.Argument(
        None, help="RUN_DIR, or a CONFIG (designs and simulates first if needed); "
                   "default: the most recent run"),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
    junit: Optional[Path] = typer.Option(
        None, "--junit", help="Also write the checks as a JUnit XML test report to FILE "
                              "(bounded and failed checks are failures)."),
):
    """Check every claim of the design and simulation without the solver.

    Exit 0 only if every check passes; 1 if any is bounded or fails; 2 for bad input.
    Example: pfctl verify results/paper_circle, or pfctl verify configs/paper_circle.yaml
    """
    _call(commands.verify, target, as_json, junit)


@app.command()
def export(
    run_dir: Path = typer.Argument(..., help="Run directory with design.h5 and sim.h5"),
    fmt: str = typer.Option(..., "--format", "-f", help="c, json or ros2"),
    out: Optional[Path] = typer.Option(None, "--out", "-o",
                                       help="Output directory (default RUN_DIR/export/FORMAT)"),
    allow_uncertified: bool = typer.Option(
        False, "--allow-uncertified",
        help="Export a design that does not verify; its files say UNCERTIFIED and why."),
):
    """Write the verified control law as C99 code, JSON or a ROS 2 parameter file.

    Verifies RUN_DIR first (in-process); exit 1 if it does not pass. See docs/export.md.
    Example: pfctl export results/paper_circle --format c
    """
    from . import workflows

    s = _run(lambda: workflows.run_export(run_dir, fmt, out, allow_uncertified))
    if s["certified"]:
        _say(f"export: {s['format']} (certified: verify {s['verify']})")
    else:
        _say(f"export: {s['format']} UNCERTIFIED ({s['reason']})")
    for f in s["files"]:
        _say(f"  wrote {f}")


@app.command()
def init(
    target: Path = typer.Argument(Path("pfctl.yaml"), help="Where to write the starter spec"),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing file."),
):
    """Write a commented starter spec.

    Example: pfctl init my_study.yaml && pfctl design my_study.yaml
    """
    from importlib.resources import files

    from .errors import InputError
    from .io.hdf5 import write_text_atomic

    def write():
        import os
        import stat

        try:
            st = os.lstat(target)
        except FileNotFoundError:
            st = None
        except OSError as exc:
            raise InputError(f"{target}: cannot inspect ({exc.strerror})") from None
        if st is not None and stat.S_ISDIR(st.st_mode):
            raise InputError(f"{target}: is a directory; expected a file name")
        if st is not None and not stat.S_ISREG(st.st_mode):
            kind = ("a symbolic link" if stat.S_ISLNK(st.st_mode) else
                    "a FIFO" if stat.S_ISFIFO(st.st_mode) else
                    "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                    else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise InputError(f"{target}: is {kind}; init writes or replaces regular files "
                             "only (even with --force)")
        if st is not None and not force:
            raise InputError(f"{target}: exists; use --force to overwrite")
        write_text_atomic(target, (files("pfctl") / "data" / "starter.yaml").read_text())

    _run(write)
    _say(f"wrote {target}")


class Progress:
    """One stderr line: done/total, scenarios per second and ETA (TTY only); passed to
    :func:`pfctl.sweep.run_study` as ``on_progress(done, total)``."""

    def __init__(self, enabled: bool = True, stream=None):
        import sys

        self.stream = stream or sys.stderr
        self.enabled = enabled and getattr(self.stream, "isatty", lambda: False)()
        self.start_done = None
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        import time

        if self.start_done is None:
            self.start_done, self.t0 = done, time.perf_counter()
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        new = done - self.start_done
        rate = new / el if el > 0 else 0.0
        left = total - done
        eta = "0 s" if left <= 0 else (f"{left / rate:.0f} s" if rate > 0 else "?")
        width = 30
        fill = int(width * done / max(total, 1))
        self.stream.write(f"\rsweep [{'#' * fill}{'.' * (width - fill)}] {done}/"
                          f"{total}  {rate:.1f} scenarios/s  ETA {eta}   ")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()
            self.shown = False


@app.command()
def sweep(
    study: Path = typer.Argument(..., help="Study YAML, e.g. configs/sweep_small.yaml"),
    out: Optional[Path] = typer.Option(None, "--out", "-o",
                                       help="Output directory (default results/<study stem>)"),
    workers: Optional[int] = typer.Option(
        None, "--workers", "-j", min=1,
        help="Local worker processes (default and maximum: the cores; "
             "PFCTL_OVERSUBSCRIBE=1 allows more; not used with --scheduler)"),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", help="Run on an existing Dask cluster, e.g. tcp://host:8786"),
    connect_timeout: float = typer.Option(
        10.0, "--connect-timeout", min=0.1,
        help="Seconds to wait for the Dask scheduler to answer"),
):
    """Run a batch study (grid and/or Monte Carlo); write DIR/table.csv, table.h5, plots.

    Each scenario is designed (cached in DIR/designs/), simulated and verified; finished
    scenarios are kept in DIR/scenarios/, so a rerun does only what is missing; a failed
    scenario is a row with its reason.

    Example: pfctl sweep configs/sweep_mc.yaml --out results/mc --workers 2
    """
    import os

    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")  # before numpy loads (also when not run via main)
    from . import sweep as sweep_mod

    bar = Progress(not _state["quiet"])

    def work():
        try:
            return sweep_mod.run_study(study, out, workers=workers, scheduler=scheduler,
                                       on_progress=bar, connect_timeout=connect_timeout)
        finally:
            bar.close()  # before any error line

    s = _run(work)
    counts = ", ".join(f"{v} {k}" for k, v in sorted(s["status_counts"].items()))
    _say(f"sweep: {s['scenarios']} scenarios ({s['run']} run, {s['already_done']} already "
         f"done): {counts}")
    _say(f"  designs      {s['designs_solved']} solved, {s['designs_cached']} cached")
    _say(f"  wall_time    {s['wall_time']:.1f} s ({s['scenarios_per_second']:.1f} scenarios/s)")
    if s.get("compare"):
        from .sweep.summary import summary_lines

        for line in summary_lines(s["compare"]):
            _say(line)
    for f in s["files"]:
        _say(f"  wrote {f}")


def main():
    """The typer app with BLAS single-threaded (:func:`pfctl.entry.main`, the console
    script, calls it for every command line it does not run itself)."""
    import os

    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    app()


if __name__ == "__main__":
    main()
