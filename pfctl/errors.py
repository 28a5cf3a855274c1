"""Exceptions with their exit codes.

Exit codes (documented in the README):
0 ok, 1 verification failed, 2 bad input, 3 infeasible design or numerical failure.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_VERIFY_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_NUMERICAL = 3


class PfctlError(Exception):
    """Base class: every pfctl error carries a one-line message and an exit code."""

    exit_code = EXIT_NUMERICAL

    def __str__(self) -> str:
        # one line, always: a newline in a file name or key must not split the message
        return super().__str__().replace("\r", "\\r").replace("\n", "\\n")


class InputError(PfctlError):
    """Bad input: a file that is missing, malformed, foreign or inconsistent."""

    exit_code = EXIT_BAD_INPUT


class SpecError(InputError):
    """A spec value that is refused. ``path`` is the dotted key path."""

    def __init__(self, path: str, message: str, source: str | None = None):
        self.path = path
        self.source = source
        self.message = message
        """The bare message, without source and key path (for re-raising with a source)."""
        where = f"{source}: " if source else ""
        key = f"{path}: " if path else ""
        super().__init__(f"{where}{key}{message}")

    def __reduce__(self):  # pickled by its own arguments (a forked validation sends it)
        return type(self), (self.path, self.message, self.source), self.__dict__


class InfeasibleError(PfctlError):
    """The LMIs have no solution, or the solver's certificate does not recheck."""

    exit_code = EXIT_NUMERICAL


class NumericalError(PfctlError):
    """A numerical failure (ill-conditioning, divergence that cannot be reported)."""

    exit_code = EXIT_NUMERICAL


class DiskFullError(PfctlError):
    """The disk (or quota) is full: nothing was written (exit 3)."""

    exit_code = EXIT_NUMERICAL


class BudgetError(InputError):
    """A spec or command that would exceed a resource budget (time, memory, disk), refused
    before the work starts, with the estimate (exit 2)."""
