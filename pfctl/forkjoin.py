"""One function call in a forked child while the caller computes something else.

``fork_call(fn, *args, **kwargs)`` forks (Linux only) and runs ``fn`` in the child, which
sends back ``pickle.dumps(("ok", value))`` or ``("err", exc)`` over a pipe and always ends
with ``os._exit`` (never the parent's atexit handlers, ``finally`` blocks or buffered
stdio). ``Pending.result()`` returns ``fn``'s value, re-raises its exception, and computes
``fn`` in the parent when the child died without a result (killed, crashed, a value or
exception that does not pickle): nothing is lost but time. The warnings the child emits
under the parent's filters are emitted again in the parent (``warnings.warn_explicit``
with their category, text, file and line), so a caller that records every warning, as
:func:`pfctl.commands.run` does, counts what the serial call gives; a filter on a module
name or a once-only registry does not see them as from their module. Where forking is
not possible (another platform, ``fork`` refused) or not safe (other threads run) ``fn``
runs in the parent at ``result()``; :func:`deferred` does that on purpose.

The child is a copy of the parent's memory: ``fn`` must be a pure function of its
arguments and of state that exists before the fork (same code, same data: the same
numbers, bit for bit, as pickle round-trips floats and arrays exactly). Use the returned
:class:`Pending` as a context manager: leaving the block without ``result()`` (an
exception, Ctrl-C) kills and reaps the child. No pfctl imports: mechanism only.
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
import threading
import warnings

_UNSET = object()


def can_fork() -> bool:
    """Whether :func:`fork_call` forks here (Linux with ``os.fork``)."""
    return sys.platform.startswith("linux") and hasattr(os, "fork")


def spare_cpu(cpus: int) -> bool:
    """Whether one of ``cpus`` CPUs is idle now: fewer runnable tasks than ``cpus`` in
    ``/proc/loadavg`` (its fourth field, this process included; the least of three
    reads, one read often catching a passing kernel thread; True where it cannot be read),
    and no cgroup CPU quota below two CPUs (:func:`cgroup_cpus`). A child beside a
    busy machine only time-shares a core with its parent, at the fork's cost (~15 ms CPU
    on ``pfctl design``). ``/proc/loadavg`` counts the whole host: in a container on a
    busy host this says no."""
    if cgroup_cpus() < 2:
        return False
    try:
        runnable = []
        for _ in range(3):
            with open("/proc/loadavg", encoding="ascii") as f:
                runnable.append(int(f.read().split()[3].split("/")[0]))
        return min(runnable) < cpus
    except (OSError, ValueError, IndexError):
        return True


CGROUP_ROOT = "/sys/fs/cgroup"
"""Where the cgroup v2 hierarchy is mounted."""


def cgroup_cpus() -> float:
    """The CPUs the cgroup v2 quotas allow this process: the least ``quota / period`` of
    ``cpu.max`` in its cgroup (``/proc/self/cgroup``) and every parent up to
    :data:`CGROUP_ROOT`; ``inf`` without a quota or where none can be read (cgroup v1's
    ``cpu.cfs_quota_us`` is not read)."""
    try:
        with open("/proc/self/cgroup", encoding="ascii") as f:
            rel = next((line.split(":", 2)[2].strip() for line in f
                        if line.startswith("0::")), "/")
    except (OSError, IndexError):
        rel = "/"
    parts = [p for p in rel.split("/") if p and p != ".."]
    best = float("inf")
    for depth in range(len(parts), -1, -1):
        try:
            with open(os.path.join(CGROUP_ROOT, *parts[:depth], "cpu.max"),
                      encoding="ascii") as f:
                quota, period = f.read().split()[:2]
            if quota != "max":
                best = min(best, int(quota) / int(period))
        except (OSError, ValueError, ZeroDivisionError):
            continue
    return best


def threads_alive() -> int:
    """Threads of this process: the operating system's count (``/proc/self/task``, which
    sees a native library's threads too, e.g. OpenBLAS's pool), else Python's."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return threading.active_count()


class ChildTraceback(Exception):
    """The child's traceback, as the ``__cause__`` of its exception re-raised here (what
    :mod:`concurrent.futures` does for a process pool)."""

    def __str__(self) -> str:
        return f"in the forked child:\n{self.args[0]}"


class Pending:
    """The result of one :func:`fork_call` (or :func:`deferred`) call."""

    def __init__(self, fn, args, kwargs, pid: int | None = None, fd: int | None = None):
        self._call = (fn, args, kwargs)
        self.pid, self._fd = pid, fd
        self._owner = os.getpid()  # the process whose child this is
        self.forked = pid is not None
        """Whether ``fn`` was started in a child."""
        self.fell_back = False
        """Whether the child ended without a result and ``fn`` ran in the parent."""
        self._value = _UNSET

    def result(self):
        """``fn``'s value (from the child, else computed here; remembered); its exception
        re-raised."""
        if self._value is _UNSET:
            self._value = self._join()
        return self._value

    def _join(self):
        fn, args, kwargs = self._call
        if self.pid is None:
            return fn(*args, **kwargs)
        data = self._read()  # to EOF before waitpid: a large result fills the pipe
        pid, self.pid = self.pid, None  # reaped below, with Ctrl-C held (the pipe's EOF
        held = _hold_sigint()  # came at the child's exit: the wait is short)
        try:
            _, status = os.waitpid(pid, 0)
        finally:
            _release(held)
        try:
            if os.waitstatus_to_exitcode(status) != 0:
                raise EOFError("the child ended without a result")
            tag, value, caught = pickle.loads(data)
        except Exception:  # noqa: BLE001 - died, crashed or did not pickle: compute here
            self.fell_back = True
            return fn(*args, **kwargs)
        for message, category, filename, lineno in caught:
            warnings.warn_explicit(message, category, filename, lineno)
        if tag == "err":
            exc, text = value
            raise exc from ChildTraceback(text)
        return value

    def cancel(self) -> None:
        """Kill and reap the child if it has not been joined (idempotent). In another
        process (a copy of this object in a later fork's child) only the copy of the pipe
        is closed: the child is not that process's to kill."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self.pid is not None and os.getpid() != self._owner:
            self.pid = None
        if self.pid is not None:
            pid, self.pid = self.pid, None
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:  # already ended (a zombie until reaped)
                pass
            try:
                os.waitpid(pid, 0)
            except ChildProcessError:  # reaped already
                pass

    def __del__(self) -> None:  # dropped without result() or cancel(): no fd, no zombie
        try:
            self.cancel()
        except Exception:  # noqa: BLE001 - at interpreter exit, os may be gone
            pass

    def __enter__(self) -> Pending:
        return self

    def __exit__(self, *exc) -> None:
        self.cancel()

    def _read(self) -> bytes:
        chunks = []
        assert self._fd is not None
        while chunk := os.read(self._fd, 1 << 16):
            chunks.append(chunk)
        os.close(self._fd)
        self._fd = None
        return b"".join(chunks)


def deferred(fn, /, *args, **kwargs) -> Pending:
    """A :class:`Pending` that computes ``fn`` in this process at ``result()``."""
    return Pending(fn, args, kwargs)


def fork_call(fn, /, *args, **kwargs) -> Pending:
    """Start ``fn(*args, **kwargs)`` in a forked child (see the module docstring); where
    that is not possible, as :func:`deferred`; also in a process with other threads
    (:func:`threads_alive`: the child would have only this one, and a lock another thread
    holds would never be released there; Python 3.12 warns of it), and under a profiler
    or a tracer (the child's work would be missing from its output, e.g. coverage's)."""
    if (not can_fork() or threads_alive() > 1 or sys.getprofile() is not None
            or sys.gettrace() is not None):
        return deferred(fn, *args, **kwargs)
    for stream in (sys.stdout, sys.stderr):  # else buffered output is printed twice
        if stream is not None:
            stream.flush()
    try:
        r, w = os.pipe()
    except OSError:
        return deferred(fn, *args, **kwargs)
    # Ctrl-C is held from before the fork until the child ignores it and the parent holds
    # its Pending (an interrupt in between would leave the child unowned)
    held = _hold_sigint()
    try:
        pid = os.fork()
    except OSError:  # e.g. EAGAIN at the process limit
        _release(held)
        os.close(r)
        os.close(w)
        return deferred(fn, *args, **kwargs)
    if pid == 0:  # the child: never returns
        try:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's
            _release(held)
            os.close(r)
            _child(w, fn, args, kwargs)
        finally:
            os._exit(0)
    try:
        os.close(w)
        return Pending(fn, args, kwargs, pid, r)
    finally:
        _release(held)


def _hold_sigint():
    """Block SIGINT in this thread (delivered at :func:`_release`, which restores the mask
    this returns); None where it cannot be blocked (then nothing is held)."""
    try:
        return signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    except (AttributeError, OSError, ValueError):
        return None


def _release(held) -> None:
    if held is not None:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


def _child(w: int, fn, args, kwargs) -> None:
    with warnings.catch_warnings(record=True) as log:  # the filters stay the parent's
        try:
            out: tuple = ("ok", fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered to the parent
            import traceback

            out = ("err", (exc, traceback.format_exc()))
    caught = [(m.message, m.category, m.filename, m.lineno) for m in log]
    try:
        data = pickle.dumps((*out, caught), pickle.HIGHEST_PROTOCOL)
    except BaseException:  # noqa: BLE001 - the parent computes it itself
        os._exit(1)
    view = memoryview(data)
    while view:
        view = view[os.write(w, view):]
